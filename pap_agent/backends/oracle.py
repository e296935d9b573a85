"""An oracle VLM that answers from the ground-truth ERP mask (geometry ceilings, demos)."""

from __future__ import annotations

import json

import numpy as np
import panogeo as pg

from .base import Detections
from .scripted import mask_box


class OracleVLM:
    """Routes like a perfect VLM: the grid cells the GT mask touches, ``small`` from its size.

    Args:
      gt_mask: ``(H, W)`` bool GT mask on the ERP.
      object_name: the name it answers with.
      cols: the grid's columns; must be the pipeline's ``grid_cols``
        (`for_config` takes it from a config).
      rows: the grid's rows; must be the pipeline's ``grid_rows``.
      small_fraction: a one-cell target covering less than this fraction of
        its cell is "small".
      drop_fraction: the paper's error model: a cell holding less
        than ``drop_fraction`` of the object's pixels is left out with
        probability ``drop_rate`` (seeded).
      drop_rate: the probability of leaving such a cell out.
    """

    def __init__(self, gt_mask: np.ndarray, object_name: str, cols: int = 4, rows: int = 3, small_fraction: float = 0.1, drop_fraction: float = 0.0, drop_rate: float = 0.0, seed: int = 0):
        self.gt = np.asarray(gt_mask, bool)
        self.name = object_name
        self.cols, self.rows = cols, rows
        self.small_fraction = small_fraction
        self.drop_fraction, self.drop_rate = drop_fraction, drop_rate
        self.rng = np.random.default_rng(seed)
        self.region = pg.SphericalRegion.full_sphere()

    @classmethod
    def for_config(cls, gt_mask: np.ndarray, object_name: str, config, **kwargs) -> "OracleVLM":
        """An oracle on the grid of ``config`` (a `PapConfig`): ``grid_cols`` x ``grid_rows``."""
        return cls(gt_mask, object_name, cols=config.grid_cols, rows=config.grid_rows, **kwargs)

    def chat(self, image: np.ndarray, prompt: str, *, system: str | None = None) -> str:
        grid = pg.Grid(self.region, self.cols, self.rows)
        counts = []
        for i in range(1, grid.num_cells + 1):
            win = pg.region_window(grid.cell(i), self.gt.shape)
            counts.append(int(win.crop(self.gt).sum()))
        counts = np.array(counts)
        total = counts.sum()
        if total == 0:
            return "### Thinking\nI cannot see the object here.\n### Output\n{\"grid_boxes\": []}"
        cells = [int(i) + 1 for i in np.flatnonzero(counts)]
        if len(cells) > 1 and self.drop_rate > 0:
            keep = [c for c in cells if not (counts[c - 1] < self.drop_fraction * total and self.rng.random() < self.drop_rate)]
            cells = keep or cells
        small = False
        if len(cells) == 1:
            win = pg.region_window(grid.cell(cells[0]), self.gt.shape)
            small = total < self.small_fraction * win.height * win.width
            if small:
                self.region = grid.cell(cells[0])
        if "sub_grid_boxes" in prompt:  # the authors' round-2 prompt asks for the sub-cells only
            return json.dumps(dict(sub_grid_boxes=cells))
        answer = dict(grid_boxes=cells, task="", object_name=self.name, object_part=self.name, small=bool(small))
        return f"### Thinking\nOracle answer from the ground truth.\n### Output\n{json.dumps(answer)}"


class GroundTruthView:
    """Detector and segmenter in one: the GT mask as the current view sees it (geometry ceilings).

    The pipeline calls `on_view` before grounding each image; the
    detector answer is the box (and an inner point) of the visible GT, the
    segmenter answer is the visible GT itself, so any IoU lost is the
    pipeline's geometry (routing cells, gaze coverage, resampling).
    """

    def __init__(self, gt_mask: np.ndarray):
        self.gt = np.asarray(gt_mask, bool)
        self.view_mask: np.ndarray | None = None

    def on_view(self, camera, window, image_hw, erp_hw, *, crop=None) -> None:
        from ..imaging import resize

        if camera is not None:
            gt = self.gt
            if gt.shape != tuple(erp_hw):
                gt = resize(gt, erp_hw[1], erp_hw[0])
            view = np.asarray(pg.gaze(gt, camera, mode="nearest"))
        else:
            view = resize(window.crop(self.gt), image_hw[1], image_hw[0])
        self.view_mask = view if crop is None else view[crop[1] : crop[3], crop[0] : crop[2]]

    def detect(self, image: np.ndarray, query: str) -> Detections:
        box = None if self.view_mask is None else mask_box(self.view_mask)
        if box is None:
            return Detections(query=query)
        ys, xs = np.nonzero(self.view_mask)
        i = len(ys) // 2  # a pixel of the mask, as a point prompt (its centre, image coordinates)
        return Detections(boxes=box[None], scores=[1.0], points=[[xs[i] + 0.5, ys[i] + 0.5]], query=query)

    def segment(self, image: np.ndarray, prompts, *, multimask: str = "auto") -> np.ndarray:
        h, w = image.shape[:2]
        m = np.zeros((h, w), bool) if self.view_mask is None or self.view_mask.shape != (h, w) else self.view_mask
        return np.repeat(m[None], len(prompts), axis=0)


ANSWER_FORMATS = ("box_point", "a4_agent")


class AnswerOracle:
    """A VLM that answers in a method's own format from the GT as the image it is sent shows it.

    ``"box_point"``: ``<answer>[{"bbox_2d": [...], "point_2d": [...]}]</answer>``
    (VisionReasoner, Affordance-R1) in pixels of the sent image; ``"a4_agent"``:
    A4-Agent's thinker JSON (``object_part``, a normalised ``part_bbox`` and
    ``key_points``). The box is the visible GT's tight box, the point the
    centre of one of its pixels. View-aware: told which view or ERP resize the
    next image is (`ViewAware`), it reads the GT
    as that image sees it, resized to the image's size; untold, the image is
    taken for the whole ERP.
    """

    def __init__(self, gt_mask: np.ndarray, object_name: str, fmt: str = "box_point"):
        if fmt not in ANSWER_FORMATS:
            raise ValueError(f"fmt must be one of {ANSWER_FORMATS}, got {fmt!r}")
        self.view = GroundTruthView(gt_mask)
        self.name = object_name
        self.fmt = fmt

    def on_view(self, camera, window, image_hw, erp_hw, *, crop=None) -> None:
        self.view.on_view(camera, window, image_hw, erp_hw, crop=crop)

    def visible(self, h: int, w: int) -> np.ndarray:
        """The GT as an ``(h, w)`` image of the current view (or of the whole ERP) shows it."""
        from ..imaging import resize

        m = self.view.view_mask if self.view.view_mask is not None else self.view.gt
        return m if m.shape == (h, w) else resize(m, w, h)

    def chat(self, image: np.ndarray, prompt: str, *, system: str | None = None) -> str:
        h, w = image.shape[:2]
        m = self.visible(h, w)
        box = mask_box(m)
        if box is None:
            items, point = [], None
        else:
            ys, xs = np.nonzero(m)
            i = len(ys) // 2
            point = [int(xs[i]), int(ys[i])]  # a pixel of the object; its index is its image coordinate less 0.5
            items = [dict(bbox_2d=[int(v) for v in box], point_2d=point)]
        if self.fmt == "box_point":
            return f"<think>Oracle answer from the ground truth.</think><answer>{json.dumps(items)}</answer>"
        b = [0.0, 0.0, 0.0, 0.0] if box is None else [round(float(box[0]) / w, 3), round(float(box[1]) / h, 3), round(float(box[2]) / w, 3), round(float(box[3]) / h, 3)]
        p = [[0.5, 0.5]] if point is None else [[round((point[0] + 0.5) / w, 3), round((point[1] + 0.5) / h, 3)]]
        answer = dict(task="", object_name=self.name, object_part=self.name, part_bbox=b, key_points=p)
        return f"### Thinking\nOracle answer from the ground truth.\n### Output\n{json.dumps(answer)}"
