"""Headless rgb_array rendering of a raw MAgent2 ``GridWorld``."""

from __future__ import annotations

from typing import Any

import numpy as np
from magent2 import Renderer


class AnyGroupsRenderer(Renderer):
    """MAgent2's renderer, with a banner that accepts any number of groups.

    The stock ``Renderer.get_banners`` only handles 1, 2 or 4 groups; Battle-Gathering has 3
    engine groups (red, blue, food).
    """

    def get_banners(self, frame_id: int, resolution: Any) -> list:
        """Banner text: alive counts of every group, 'a vs b vs c'."""
        groups = self.env._get_groups_info()
        parts: list[tuple[str, tuple[int, int, int]]] = []
        for i, handle in enumerate(self.handles):
            if i:
                parts.append((" vs ", (0, 0, 0)))
            color = tuple(int(a) for a in groups[i][2:])
            parts.append((f"{int(np.sum(self.env.get_alive(handle)))}", color))
        return [tuple(parts)]


def render_world(world: Any, map_size: int, cache: dict[int, Any], key: int = 0) -> np.ndarray:
    """Render ``world`` to an (H, W, 3) uint8 array, caching the renderer in ``cache[key]``."""
    if key not in cache:
        cache[key] = AnyGroupsRenderer(world, map_size, "rgb_array")
    return cache[key].render("rgb_array")
