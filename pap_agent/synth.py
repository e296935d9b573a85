"""Synthetic panoramas with exact masks: textured planar objects placed on the sphere through panogeo."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import panogeo as pg


@dataclasses.dataclass
class SynthObject:
    """A flat rectangle facing the viewer, seen at (yaw, pitch) with an angular size."""

    name: str
    yaw_deg: float
    pitch_deg: float
    width_deg: float
    height_deg: float
    roll_deg: float = 0.0
    color: tuple[int, int, int] = (220, 40, 40)


def room_background(erp_hw: tuple[int, int], seed: int = 0) -> np.ndarray:
    """A room-like ERP: floor, walls with panels and a ceiling, mild noise."""
    h, w = erp_hw
    rng = np.random.default_rng(seed)
    lon, lat = (np.asarray(a) for a in pg.erp_grid_lonlat((h, w)))
    img = np.empty((h, w, 3), np.float32)
    wall = np.array([205, 195, 175], np.float32)
    img[:] = wall
    img[lat < -0.35] = [120, 95, 70]  # floor
    img[lat > 0.6] = [235, 235, 240]  # ceiling
    panels = (np.floor((lon + math.pi) / (math.pi / 8)) % 2 == 0) & (np.abs(lat) < 0.35)
    img[panels] *= 0.9
    img += rng.normal(0, 4, img.shape).astype(np.float32)
    return np.clip(img, 0, 255).astype(np.uint8)


def render_object(erp: np.ndarray, obj: SynthObject, view_px: int = 256) -> np.ndarray:
    """Paint ``obj`` into ``erp`` in place; returns its exact ERP mask ``(H, W)`` bool."""
    h, w = erp.shape[:2]
    vw, vh, _, _ = pg.view_shape(math.radians(obj.width_deg), math.radians(obj.height_deg), size=view_px)
    cam = pg.Camera.from_degrees(obj.yaw_deg, obj.pitch_deg, obj.roll_deg, obj.width_deg, obj.height_deg, width=vw, height=vh)
    yy, xx = np.mgrid[0:vh, 0:vw]
    stripes = ((xx // max(2, vw // 8) + yy // max(2, vh // 8)) % 2).astype(np.float32)
    tex = (np.asarray(obj.color, np.float32) * (0.75 + 0.25 * stripes[..., None])).astype(np.uint8)
    res = pg.backproject_window(tex, cam, (h, w), mode="nearest")
    res.window.paste(res.values, out=erp, where=res.valid)
    return res.window.paste(res.valid, fill=False)


def make_scene(erp_hw: tuple[int, int], objects: list[SynthObject], seed: int = 0) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """A background with the objects painted in order; returns the ERP and each object's visible mask."""
    erp = room_background(erp_hw, seed)
    masks: dict[str, np.ndarray] = {}
    for obj in objects:
        m = render_object(erp, obj)
        for k in masks:  # later objects occlude earlier ones
            masks[k] &= ~m
        masks[obj.name] = m
    return erp, masks
