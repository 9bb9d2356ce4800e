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


def test_png_encoder_roundtrip_header():
    import numpy as np

    from tapas_mcp.world.base import encode_png

    png = encode_png(np.zeros((4, 6, 3), dtype=np.uint8))
    assert png.startswith(b"\x89PNG\r\n\x1a\n") and b"IHDR" in png and png.endswith(b"IEND\xaeB`\x82")
