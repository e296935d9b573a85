"""PAP-Synth: a seeded synthetic benchmark with exact masks, written in PAP-12K's released layout.

Each scene is a room-like panorama with several flat textured objects placed
on the sphere through panogeo (so masks are exact). Object kinds follow
PAP-12K's difficulties in roughly its proportions (about 30% Hard): normal,
tiny (< 0.1% of the pixels), huge (> 30%), split by the seam, near a pole,
and strongly distorted (large and at high latitude).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import panogeo as pg
from panogeo.io import write_image

from ..synth import SynthObject, make_scene

SCENE_TYPES = ("balcony", "bathroom", "bedroom", "classroom", "corridor", "gym", "kitchen", "livingroom", "office", "pantry", "workshop", "others")
NOUNS = ("chair", "lamp", "screen", "door", "cabinet", "poster", "box", "board", "clock", "mirror", "rug", "shelf")
COLORS = {"red": (220, 40, 40), "blue": (40, 70, 220), "green": (40, 180, 70), "yellow": (230, 210, 40), "purple": (150, 50, 190), "orange": (240, 140, 30), "cyan": (40, 200, 210), "pink": (240, 120, 180)}
KINDS = ("normal",) * 9 + ("tiny", "huge", "seam", "pole", "distorted")  # about 30% Hard, as PAP-12K
TEMPLATES = ("I want to use the {name}.", "Where is the {name}?", "Show me the {name} so I can reach it.")


def _object(kind: str, name: str, color, rng: np.random.Generator) -> SynthObject:
    u = rng.uniform
    if kind == "tiny":
        return SynthObject(name, u(-180, 180), u(-30, 30), u(1.0, 2.0), u(0.8, 1.6), color=color)
    if kind == "huge":
        return SynthObject(name, u(-180, 180), -90.0 + u(0, 5), 160.0, 160.0, roll_deg=u(-180, 180), color=color)
    if kind == "seam":
        return SynthObject(name, 180.0 + u(-6, 6), u(-25, 25), u(20, 45), u(15, 35), color=color)
    if kind == "pole":
        return SynthObject(name, u(-180, 180), float(np.sign(u(-1, 1)) or 1) * u(70, 85), u(20, 40), u(20, 40), roll_deg=u(-180, 180), color=color)
    if kind == "distorted":
        return SynthObject(name, u(-180, 180), float(np.sign(u(-1, 1)) or 1) * u(45, 60), u(60, 90), u(40, 60), color=color)
    return SynthObject(name, u(-180, 180), u(-35, 35), u(8, 35), u(6, 30), roll_deg=u(-10, 10), color=color)


def generate(out_dir, n_scenes: int = 6, objects_per_scene: int = 3, erp_hw: tuple[int, int] = (512, 1024), seed: int = 0) -> Path:
    """Write PAP-Synth into ``out_dir``; returns it. The same seed gives the same files.

    Also writes ``synth_info.jsonl``: each object's kind and placement.
    """
    out = Path(out_dir)
    rng = np.random.default_rng(seed)
    info = []
    for i in range(n_scenes):
        scene_type = SCENE_TYPES[i % len(SCENE_TYPES)]
        scene_id = f"synth_{seed}_{i:04d}"
        colors = rng.permutation(list(COLORS))[:objects_per_scene]
        nouns = rng.permutation(NOUNS)[:objects_per_scene]
        kinds = [KINDS[k] for k in rng.integers(0, len(KINDS), objects_per_scene)]
        objs = [_object(k, f"{c} {n}", COLORS[c], rng) for k, c, n in zip(kinds, colors, nouns, strict=True)]
        # Big objects first so small ones stay visible on top of them.
        order = sorted(range(len(objs)), key=lambda j: -objs[j].width_deg * objs[j].height_deg)
        objs = [objs[j] for j in order]
        kinds = [kinds[j] for j in order]
        erp, masks = make_scene(erp_hw, objs, seed=seed * 1000 + i)
        scene_dir = out / scene_type / scene_id
        scene_dir.mkdir(parents=True, exist_ok=True)
        from PIL import Image

        Image.fromarray(erp).save(scene_dir / f"{scene_id}.jpg", quality=95)
        for obj, kind in zip(objs, kinds, strict=True):
            m = masks[obj.name]
            if not m.any():
                continue
            obj_dir = scene_dir / obj.name.replace(" ", "_")
            write_image(obj_dir / "mask.png", m)
            qs = [t.format(name=obj.name) for t in TEMPLATES[: 1 + int(rng.integers(0, 2))]]
            (obj_dir / "affordance_question.txt").write_text("\n".join(qs) + "\n", encoding="utf-8")
            crit = pg.hard_criteria(m)
            info.append(dict(scene_type=scene_type, scene_id=scene_id, object=obj_dir.name, kind=kind, yaw_deg=obj.yaw_deg, pitch_deg=obj.pitch_deg, width_deg=obj.width_deg, height_deg=obj.height_deg, pixel_fraction=crit.pixel_fraction, hard=crit.hard))
    with open(out / "synth_info.jsonl", "w", encoding="utf-8") as f:
        for rec in info:
            f.write(json.dumps(rec) + "\n")
    return out
