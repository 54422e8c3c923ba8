"""Observation encoder e(o_j) (paper Eq. 10) and message encoder m_j = e(h_j) (Eq. 11)."""

from __future__ import annotations

import torch
from tensordict.nn import TensorDictModule
from tensordict.utils import NestedKey
from torch import nn


class _ObservationNet(nn.Module):
    def __init__(self, obs_dim: int, hidden: int, view_shape: tuple[int, int, int] | None):
        super().__init__()
        self.mlp = nn.Sequential(nn.Linear(obs_dim, hidden), nn.ReLU())
        self.conv: nn.Module | None = None
        out = hidden
        if view_shape is not None:
            c, h, w = view_shape
            self.conv = nn.Sequential(
                nn.Conv2d(c, 16, 3, stride=2),
                nn.ReLU(),
                nn.Conv2d(16, 16, 3, stride=2),
                nn.ReLU(),
                nn.Flatten(),
            )
            with torch.no_grad():
                flat = self.conv(torch.zeros(1, c, h, w)).shape[-1]
            out += flat
        self.proj = nn.Sequential(nn.Linear(out, hidden), nn.ReLU())

    def forward(self, obs: torch.Tensor, view: torch.Tensor | None = None) -> torch.Tensor:
        x = self.mlp(obs)
        if self.conv is not None:
            assert view is not None
            lead = view.shape[:-3]
            v = self.conv(view.reshape(-1, *view.shape[-3:])).reshape(*lead, -1)
            x = torch.cat([x, v], dim=-1)
        return self.proj(x)


class ObservationEncoder(TensorDictModule):
    """Fully connected observation encoder ``e(o_j)`` (paper Eq. 10), optionally with a small
    conv net over the MAgent2 view grid (the original MFQ/MFAC input).

    Reads ``(group, "observation")`` ``[*B, n, obs_dim]`` (and ``(group, "view")``
    ``[*B, n, C, H, W]`` when ``view_shape`` is given), writes ``(group, "embedding")``
    ``[*B, n, hidden]``.

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> enc = ObservationEncoder(obs_dim=10, hidden=32, group="red")
        >>> td = TensorDict({"red": {"observation": torch.randn(2, 5, 10)}}, [2])
        >>> enc(td)["red", "embedding"].shape
        torch.Size([2, 5, 32])
    """

    def __init__(
        self,
        obs_dim: int,
        hidden: int = 64,
        *,
        group: str = "agents",
        view_shape: tuple[int, int, int] | None = None,
        in_keys: list[NestedKey] | None = None,
        out_keys: list[NestedKey] | None = None,
    ) -> None:
        default_in = [(group, "observation")] + ([(group, "view")] if view_shape else [])
        super().__init__(
            _ObservationNet(obs_dim, hidden, view_shape),
            in_keys=in_keys or default_in,
            out_keys=out_keys or [(group, "embedding")],
        )


class MessageEncoder(TensorDictModule):
    """Message encoder ``m_j = e(h_j)`` (paper Eq. 11): a linear layer and ReLU on the LSTM
    hidden state.

    Reads ``(group, "hidden")``, writes ``(group, "message")``.

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> msg = MessageEncoder(hidden=32, dim=16, group="red")
        >>> td = TensorDict({"red": {"hidden": torch.randn(2, 5, 32)}}, [2])
        >>> msg(td)["red", "message"].shape
        torch.Size([2, 5, 16])
    """

    def __init__(
        self,
        hidden: int = 64,
        dim: int = 64,
        *,
        group: str = "agents",
        in_keys: list[NestedKey] | None = None,
        out_keys: list[NestedKey] | None = None,
    ) -> None:
        super().__init__(
            nn.Sequential(nn.Linear(hidden, dim), nn.ReLU()),
            in_keys=in_keys or [(group, "hidden")],
            out_keys=out_keys or [(group, "message")],
        )
