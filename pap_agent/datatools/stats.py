"""Dataset statistics (the paper's statistics figure) for any dataset in a PAP-12K layout.

Per scene type: images, objects and questions; per object: mask area (pixel
fraction and solid angle), the Hard criteria of `panogeo.hard_criteria`
(> 30% or < 0.1% of the pixels, or touching both side borders), and whether
the object is *polar*: part of its mask lies at ``|latitude| >= polar_deg``
(60 degrees by default, where ERP rows are stretched at least twice).
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections import defaultdict
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Sequence

import numpy as np
import panogeo as pg
from panogeo.io import read_image

from ..eval.dataset import load_dataset
from ..eval.synth import SCENE_TYPES
from ..files import atomic_write

POLAR_DEG = 60.0


@dataclasses.dataclass(frozen=True)
class ObjectStats:
    """One annotated object (all its questions share one mask)."""

    scene_type: str
    scene_id: str
    object: str
    questions: int
    criteria: pg.HardCriteria  # the paper's Hard tests (panogeo.hard_criteria): pixel fraction, large, tiny, seam
    solid_angle_fraction: float
    polar: bool

    def to_dict(self) -> dict:
        """Flat JSON-friendly form (the criteria and ``hard`` beside the other fields)."""
        d = dataclasses.asdict(self)
        criteria = d.pop("criteria")
        return {**d, **criteria, "hard": self.criteria.hard}


@dataclasses.dataclass
class DatasetStats:
    """All objects of a dataset, plus the masks that could not be read."""

    objects: list[ObjectStats]
    unreadable: list[str]
    polar_deg: float = POLAR_DEG

    def scene_types(self) -> list[str]:
        """Scene types present, in PAP-12K's order, others after them alphabetically."""
        present = {o.scene_type for o in self.objects}
        known = [s for s in SCENE_TYPES if s in present]
        return known + sorted(present - set(known))

    def per_scene_type(self) -> dict[str, dict]:
        """``scene type -> {images, objects, questions, hard, large, tiny, seam, polar, median_area}`` (counts of objects)."""
        out = {}
        for st in self.scene_types():
            objs = [o for o in self.objects if o.scene_type == st]
            out[st] = self._row(objs)
        return out

    def totals(self) -> dict:
        """The same counts over the whole dataset."""
        return self._row(self.objects)

    @staticmethod
    def _row(objs: Sequence[ObjectStats]) -> dict:
        return dict(
            images=len({(o.scene_type, o.scene_id) for o in objs}),
            objects=len(objs),
            questions=sum(o.questions for o in objs),
            hard=sum(o.criteria.hard for o in objs),
            large=sum(o.criteria.large for o in objs),
            tiny=sum(o.criteria.tiny for o in objs),
            seam=sum(o.criteria.seam for o in objs),
            polar=sum(o.polar for o in objs),
            hard_questions=sum(o.questions for o in objs if o.criteria.hard),
            median_area=float(np.median([o.criteria.pixel_fraction for o in objs])) if objs else float("nan"),
        )

    def to_dict(self) -> dict:
        return dict(polar_deg=self.polar_deg, totals=self.totals(), per_scene_type=self.per_scene_type(), objects=[o.to_dict() for o in self.objects], unreadable=self.unreadable)


def is_polar(mask: np.ndarray, polar_deg: float = POLAR_DEG) -> bool:
    """True when part of the ERP mask ``(H, W)`` lies at ``|latitude| >= polar_deg`` (pixel edges count)."""
    region = pg.mask_region(mask)
    if region is None:
        return False
    return max(abs(region.lat_min), abs(region.lat_max)) >= math.radians(polar_deg) - 1e-12


def object_stats(scene_type: str, scene_id: str, obj: str, questions: int, mask: np.ndarray, polar_deg: float = POLAR_DEG) -> ObjectStats:
    """The statistics of one object from its ERP mask (bool or 0/255)."""
    m = pg.binarize(mask)
    crit = pg.hard_criteria(m)
    return ObjectStats(scene_type, scene_id, obj, questions, crit, pg.solid_angle_fraction(m), is_polar(m, polar_deg))


def dataset_stats(root, *, polar_deg: float = POLAR_DEG, workers: int = 2) -> DatasetStats:
    """Read every object's mask of a dataset (released layout or ``metadata.jsonl``) and collect its statistics.

    Raises:
      ValueError: no dataset or no sample there (see `load_dataset`).
    """
    samples = load_dataset(root)
    groups: dict[tuple[str, str, str], list] = defaultdict(list)
    for s in samples:
        groups[(s.scene_type, s.scene_id, s.object)].append(s)

    def one(key) -> ObjectStats | str:
        group = groups[key]
        try:
            mask = read_image(group[0].mask, "L")
        except ValueError as e:
            return f"{group[0].mask}: {e}"
        return object_stats(*key, len(group), mask, polar_deg)

    with ThreadPoolExecutor(max_workers=max(1, workers)) as pool:
        results = list(pool.map(one, sorted(groups)))
    return DatasetStats([r for r in results if isinstance(r, ObjectStats)], [r for r in results if isinstance(r, str)], polar_deg)


# --------------------------------------------------------------------------- outputs


def _pct(n: int, d: int) -> str:
    return f"{100 * n / d:.1f}%" if d else "-"


def markdown_table(stats: DatasetStats) -> str:
    """Two markdown tables: counts per scene type (with a total row), and the Hard share by criterion."""
    head = "| scene type | images | objects | questions | Hard objects | seam-crossing | polar | median mask area |\n|---|---:|---:|---:|---:|---:|---:|---:|\n"
    rows = []
    for st, r in list(stats.per_scene_type().items()) + [("**total**", stats.totals())]:
        area = "-" if math.isnan(r["median_area"]) else f"{100 * r['median_area']:.3g}%"
        rows.append(f"| {st} | {r['images']} | {r['objects']} | {r['questions']} | {r['hard']} ({_pct(r['hard'], r['objects'])}) | {r['seam']} | {r['polar']} | {area} |")
    t = stats.totals()
    n, q = t["objects"], t["questions"]
    q_of = lambda attr: sum(o.questions for o in stats.objects if getattr(o.criteria if attr != "polar" else o, attr))  # noqa: E731
    crit = (
        "\n\n| Hard criterion | objects | questions |\n|---|---:|---:|\n"
        f"| mask > 30% of the pixels | {t['large']} ({_pct(t['large'], n)}) | {_pct(q_of('large'), q)} |\n"
        f"| mask < 0.1% of the pixels | {t['tiny']} ({_pct(t['tiny'], n)}) | {_pct(q_of('tiny'), q)} |\n"
        f"| touches both side borders (seam) | {t['seam']} ({_pct(t['seam'], n)}) | {_pct(q_of('seam'), q)} |\n"
        f"| **Hard** (any) | {t['hard']} ({_pct(t['hard'], n)}) | {_pct(t['hard_questions'], q)} |\n"
        f"| polar (reaches \\|lat\\| >= {stats.polar_deg:g} deg; not a Hard criterion) | {t['polar']} ({_pct(t['polar'], n)}) | {_pct(q_of('polar'), q)} |\n"
    )
    note = f"\n{len(stats.unreadable)} mask(s) could not be read and are left out.\n" if stats.unreadable else ""
    return head + "\n".join(rows) + crit + note


def stats_figure(stats: DatasetStats, path) -> Path:
    """The statistics figure as a PNG: images / objects / questions per scene type, mask areas (log scale), Hard share, seam and polar objects."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    per = stats.per_scene_type()
    types = list(per)
    t = stats.totals()
    fig, axes = plt.subplots(2, 3, figsize=(15, 8.5), constrained_layout=True)
    colors = plt.get_cmap("tab20")(np.linspace(0, 1, max(len(types), 1), endpoint=False))
    for ax, key, title in zip(axes[0], ("images", "objects", "questions"), ("Images", "Objects", "Questions"), strict=True):
        vals = [per[s][key] for s in types]
        y = np.arange(len(types))
        ax.barh(y, vals, color=colors)
        ax.set_yticks(y, types)
        ax.invert_yaxis()
        for yi, v in zip(y, vals, strict=True):
            ax.text(v, yi, f" {v}", va="center", fontsize=9)
        ax.set_title(f"{title} per scene type ({t[key]:,} {key})")
        ax.set_xlim(0, max(vals + [1]) * 1.15)
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.spines[["top", "right"]].set_visible(False)

    ax = axes[1, 0]
    areas = np.array([max(o.criteria.pixel_fraction, 1e-7) for o in stats.objects])
    bins = np.logspace(-6, 0, 31)
    ax.hist(areas, bins=bins, color="#4c72b0", edgecolor="white")
    ax.set_xscale("log")
    for x, label in ((pg.masks.HARD_TINY_FRACTION, "0.1%"), (pg.masks.HARD_LARGE_FRACTION, "30%")):
        ax.axvline(x, color="#c44e52", ls="--", lw=1.2)
        ax.text(x, ax.get_ylim()[1] * 0.95, f" {label}", color="#c44e52", va="top")
    ax.set_xlabel("mask area (fraction of the panorama's pixels, log scale)")
    ax.set_ylabel("objects")
    ax.yaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_title("Mask area distribution")
    ax.spines[["top", "right"]].set_visible(False)

    ax = axes[1, 1]
    names = ["> 30%", "< 0.1%", "seam", "Hard (any)"]
    n = max(t["objects"], 1)
    vals = [100 * t[k] / n for k in ("large", "tiny", "seam", "hard")]
    bars = ax.bar(names, vals, color=["#dd8452", "#55a868", "#8172b3", "#c44e52"])
    for b, v, k in zip(bars, vals, ("large", "tiny", "seam", "hard"), strict=True):
        ax.text(b.get_x() + b.get_width() / 2, v, f"{v:.1f}%\n({t[k]})", ha="center", va="bottom", fontsize=9)
    ax.set_ylim(0, max(vals + [1]) * 1.3)
    ax.set_ylabel("% of objects")
    ax.set_title("Hard share by criterion")
    ax.spines[["top", "right"]].set_visible(False)

    ax = axes[1, 2]
    y = np.arange(len(types))
    seam = [per[s]["seam"] for s in types]
    polar = [per[s]["polar"] for s in types]
    ax.barh(y - 0.2, seam, height=0.4, color="#8172b3", label=f"seam-crossing ({t['seam']})")
    ax.barh(y + 0.2, polar, height=0.4, color="#64b5cd", label=f"polar, |lat| >= {stats.polar_deg:g} deg ({t['polar']})")
    ax.set_yticks(y, types)
    ax.invert_yaxis()
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=2, frameon=False)
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_title("Seam-crossing and polar objects")
    ax.spines[["top", "right"]].set_visible(False)

    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(p, dpi=110)
    plt.close(fig)
    return p


def write_stats(stats: DatasetStats, out_dir) -> dict[str, Path]:
    """Write ``stats.png``, ``stats.md`` and ``stats.json`` into ``out_dir``; returns the paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = dict(figure=stats_figure(stats, out / "stats.png"), table=atomic_write(out / "stats.md", markdown_table(stats)))
    paths["json"] = atomic_write(out / "stats.json", json.dumps(stats.to_dict(), indent=1))
    return paths


__all__ = ["DatasetStats", "ObjectStats", "dataset_stats", "is_polar", "markdown_table", "object_stats", "stats_figure", "write_stats"]
