"""A PAP-12K-layout dataset as Parquet shards for training (``pap dataset pseudo --export parquet``).

One row per question (as ``pap eval`` counts samples), with the mask as the
exact bytes of its ``mask.png``. Columns:

- ``sample_id`` (``pap eval``'s id), ``scene_type``, ``scene_id``, ``object_dir``,
  ``object`` (the description), ``question``, ``image`` (the panorama's path,
  relative to the dataset folder), ``mask`` (PNG bytes, 0/255);
- ``pseudo`` (the mask is still the data engine's: nobody saved over it),
  ``status`` (the annotation store's: annotated, approved, flagged...);
- the pseudo-label's quality signals (`quality`; null for a label made
  by people): ``detector_score``, ``segmenter_score``, ``view_agreement``, ``border_free``,
  ``border_touching_views``, ``views``, ``mask_fraction``, ``sphere_fraction``;
- the mask's spherical box, to train a 360 detector on the labels
  (``panogeo.bfov_from_mask``, degrees; null for an empty mask): ``bfov``
  ``[lon, lat, fov_x, fov_y]`` (a BFoV, as 360-Indoor labels objects) and
  ``rbfov`` ``[lon, lat, fov_x, fov_y, roll]`` (the rotated BFoV of least
  solid angle, as PANDORA labels them); ``panogeo.to_sph2pob`` converts both
  to sph2pob's convention.

``datasets.load_dataset("parquet", data_files="OUT/*.parquet")`` reads them.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

from ..eval.dataset import load_dataset

QUALITY_COLUMNS = {"detector_score": "float64", "segmenter_score": "float64", "view_agreement": "float64", "border_free": "float64", "border_touching_views": "int64", "views": "int64", "mask_fraction": "float64", "sphere_fraction": "float64"}


def _schema():
    import pyarrow as pa

    fields = [(name, pa.string()) for name in ("sample_id", "scene_type", "scene_id", "object_dir", "object", "question", "image")]
    fields += [("mask", pa.binary()), ("pseudo", pa.bool_()), ("status", pa.string())]
    fields += [(name, getattr(pa, kind)()) for name, kind in QUALITY_COLUMNS.items()]
    fields += [("bfov", pa.list_(pa.float64())), ("rbfov", pa.list_(pa.float64()))]
    return pa.schema(fields)


def mask_boxes(mask_path) -> dict:
    """``bfov`` (4 floats) and ``rbfov`` (5 floats) in degrees of an ERP mask file, both None when the mask is empty."""
    import panogeo as pg
    from panogeo.io import read_image

    mask = pg.binarize(read_image(mask_path, "L"))
    box = pg.bfov_from_mask(mask)
    if box is None:
        return dict(bfov=None, rbfov=None)
    rolled = pg.bfov_from_mask(mask, roll=True)
    return dict(bfov=[float(v) for v in box[:4]], rbfov=[float(v) for v in rolled])


def export_rows(dataset_dir):
    """The rows of `export_parquet`, one dict per question, in ``pap eval``'s sample order."""
    from .annotate.store import Store
    from .pseudo import touched_by_people

    root = Path(dataset_dir).resolve()
    for s in load_dataset(root):
        state = Store._read_json(Path(s.mask).parent / "annotation.json")
        label = state.get("pseudo_label") or {}
        quality = label.get("quality") or {}
        pseudo = bool(label) and not touched_by_people(state)
        row = dict(
            sample_id=s.sample_id, scene_type=s.scene_type, scene_id=s.scene_id, object_dir=s.object, object=str(state.get("object") or s.object.replace("_", " ")),
            question=s.question, image=Path(s.image).resolve().relative_to(root).as_posix(), mask=Path(s.mask).read_bytes(),
            pseudo=pseudo, status=Store.status(state) if state else "annotated",
        )
        row.update({k: (quality.get(k) if label else None) for k in QUALITY_COLUMNS})
        row.update(mask_boxes(s.mask))
        yield row


def export_parquet(dataset_dir, out_dir, *, rows_per_shard: int = 1000) -> list[Path]:
    """Write the dataset as ``train-XXXXX-of-YYYYY.parquet`` shards of ``rows_per_shard`` rows into ``out_dir``.

    The shards are written into a new folder beside ``out_dir`` and swapped in
    whole, so ``out_dir`` never mixes shards of two exports.

    Returns:
      The shard paths.

    Raises:
      ValueError: the dataset has no samples, or ``rows_per_shard < 1``.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    if rows_per_shard < 1:
        raise ValueError(f"rows_per_shard must be >= 1, got {rows_per_shard}")
    rows = list(export_rows(dataset_dir))
    out = Path(out_dir)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        schema = _schema()
        n = max(1, -(-len(rows) // rows_per_shard))
        names = []
        for i in range(n):
            chunk = rows[i * rows_per_shard : (i + 1) * rows_per_shard]
            name = f"train-{i:05d}-of-{n:05d}.parquet"
            pq.write_table(pa.Table.from_pylist(chunk, schema=schema), tmp / name)
            names.append(name)
        if out.exists():
            old = out.with_name(f".{out.name}.old-{os.getpid()}")
            os.replace(out, old)
            os.replace(tmp, out)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return [out / name for name in names]
