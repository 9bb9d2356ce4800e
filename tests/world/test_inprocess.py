"""World internals in process (pytest captures pybullet's fd-1 output): the runtime contact guard."""

from __future__ import annotations

import math

import pytest

pytest.importorskip("pybullet")


def test_motion_into_a_block_stops_with_collision():
    import pybullet as p

    from tapas_mcp.world.skills import SkillFailure
    from tapas_mcp.world.tabletop import TabletopWorld

    w = TabletopWorld()
    try:
        w.reset("three_blocks", 0)
        pos, _ = w.pose("green")
        down = p.getQuaternionFromEuler([math.pi, 0, 0])
        w.move_to([pos[0], pos[1], 0.2], down)
        with pytest.raises(SkillFailure) as ei:
            w.move_to([pos[0] + 0.01, pos[1] + 0.045, 0.01], down)  # a finger into the block
        assert ei.value.code == "collision" and "green" in ei.value.message
    finally:
        w.close()


def test_png_encoder_roundtrip():
    """What encode_png writes, decode_png reads back pixel for pixel (and png_size reports its size)."""
    import numpy as np

    from tapas_mcp.world.base import encode_png
    from tapas_mcp.world.png import decode_png, png_size

    rgb = np.random.default_rng(7).integers(0, 256, size=(5, 7, 3), dtype=np.uint8)
    png = encode_png(rgb)
    assert png_size(png) == (7, 5)
    back = decode_png(png)
    assert back.shape == rgb.shape and back.dtype == np.uint8 and np.array_equal(back, rgb)
