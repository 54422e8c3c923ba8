"""Observation encoder e(o_j) (paper Eq. 10) and message encoder m_j = e(h_j) (Eq. 11)."""

from __future__ import annotations

import torch
from tensordict.nn import TensorDictModule
from tensordict.utils import NestedKey
from torch import nn

VIEW_ENCODERS = ("mlp", "conv")


def _view_net(
    kind: str, view_shape: tuple[int, int, int], hidden: int, view_hidden: int | None = None
) -> nn.Module:
    """``mlp``: the flattened grid through one hidden layer of ``view_hidden`` units (default
    ``2 * hidden``), so every cell keeps its own
    weights (aiming an attack means telling apart enemies one cell apart). ``conv``: two
    stride-2 3x3 convolutions (cheap, but coarse around the agent). A stride-1 conv stack
    would keep the layout too but cost ~20x the ``mlp``'s update time on this CPU."""
    c, h, w = view_shape
    if kind == "mlp":
        width = 2 * hidden if view_hidden is None else int(view_hidden)
        return nn.Sequential(nn.Flatten(), nn.Linear(c * h * w, width), nn.ReLU())
    if kind == "conv":
        return nn.Sequential(
            nn.Conv2d(c, 16, 3, stride=2),
            nn.ReLU(),
            nn.Conv2d(16, 16, 3, stride=2),
            nn.ReLU(),
            nn.Flatten(),
        )
    raise ValueError(f"view_encoder={kind!r} must be one of {VIEW_ENCODERS}")


class _ObservationNet(nn.Module):
    def __init__(
        self,
        obs_dim: int,
        hidden: int,
        view_shape: tuple[int, int, int] | None,
        view_encoder: str = "mlp",
        view_hidden: int | None = None,
    ):
        super().__init__()
        self.mlp = nn.Sequential(nn.Linear(obs_dim, hidden), nn.ReLU())
        self.conv: nn.Module | None = None
        out = hidden
        if view_shape is not None:
            self.conv = _view_net(view_encoder, view_shape, hidden, view_hidden)
            with torch.no_grad():
                flat = self.conv(torch.zeros(1, *view_shape)).shape[-1]
            out += flat
        self.proj = nn.Sequential(nn.Linear(out, hidden), nn.ReLU())

    def forward(self, obs: torch.Tensor, view: torch.Tensor | None = None) -> torch.Tensor:
        """The feature MLP of ``obs``, joined with the view-grid branch when it is on."""
        x = self.mlp(obs)
        if self.conv is not None:
            assert view is not None
            lead = view.shape[:-3]
            v = self.conv(view.reshape(-1, *view.shape[-3:])).reshape(*lead, -1)
            x = torch.cat([x, v], dim=-1)
        return self.proj(x)


class ObservationEncoder(TensorDictModule):
    """Fully connected observation encoder ``e(o_j)`` (paper Eq. 10), optionally with an
    encoder of the MAgent2 view grid (the original MFQ/MFAC input): ``view_encoder="mlp"``
    (default, the flattened grid through ``view_hidden`` units, default ``2 * hidden``) or
    ``"conv"`` (two stride-2 convolutions).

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
        view_encoder: str = "mlp",
        view_hidden: int | None = None,
        in_keys: list[NestedKey] | None = None,
        out_keys: list[NestedKey] | None = None,
    ) -> None:
        default_in = [(group, "observation")] + ([(group, "view")] if view_shape else [])
        super().__init__(
            _ObservationNet(obs_dim, hidden, view_shape, view_encoder, view_hidden),
            in_keys=in_keys or default_in,
            out_keys=out_keys or [(group, "embedding")],
        )


class _MessageNet(nn.Sequential):
    """Linear + ReLU (parameter names as a plain ``nn.Sequential``), optionally on a
    detached input."""

    def __init__(self, hidden: int, dim: int, detach_input: bool) -> None:
        super().__init__(nn.Linear(hidden, dim), nn.ReLU())
        self.detach_input = detach_input

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """The MLP of ``x`` (detached first when ``detach_input``)."""
        return super().forward(x.detach() if self.detach_input else x)


class MessageEncoder(TensorDictModule):
    """Message encoder ``m_j = e(h_j)`` (paper Eq. 11): a linear layer and ReLU on the LSTM
    hidden state.

    Reads ``(group, "hidden")``, writes ``(group, "message")``. With ``detach_input`` no
    gradient flows back into the agent state: what trains the message (and the attention
    after it) then stays out of the encoder the Q head reads.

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
        detach_input: bool = False,
        in_keys: list[NestedKey] | None = None,
        out_keys: list[NestedKey] | None = None,
    ) -> None:
        super().__init__(
            _MessageNet(hidden, dim, detach_input),
            in_keys=in_keys or [(group, "hidden")],
            out_keys=out_keys or [(group, "message")],
        )
