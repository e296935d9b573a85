"""Static report of a run: markdown and HTML tables, plus a browsable gallery of overlays."""

from __future__ import annotations

import html
import json
from pathlib import Path

from panogeo.io import read_image

from ..imaging import PanoramaSource, overlay_mask, resize
from .metrics import breakdown, markdown_table
from .runner import scores_of, unique_results

THUMB_W = 640


def _thumb(rec: dict, run_dir: Path, out: Path) -> str | None:
    """Prediction (red) and GT (green) over the panorama, 640 px wide; returns the file name."""
    name = f"{rec['sample_id']}.jpg"
    path = out / name
    if path.is_file():
        return name
    try:
        img = PanoramaSource(rec["image"]).at_width(THUMB_W)
        img = resize(img, THUMB_W, THUMB_W // 2)
        gt = read_image(rec["mask"], "L") > 127
        vis = overlay_mask(img, gt, color=(40, 220, 60), alpha=0.45)
        if rec.get("mask_file"):
            vis = overlay_mask(vis, read_image(run_dir / rec["mask_file"], "L") > 127, color=(240, 40, 40), alpha=0.45)
    except (ValueError, OSError):
        return None
    from PIL import Image

    out.mkdir(parents=True, exist_ok=True)
    Image.fromarray(vis).save(path, quality=85)
    return name


def _gallery_sections(recs: list[dict], per: int) -> dict[str, list[dict]]:
    ok = [r for r in recs if r.get("gt_pixels") is not None]
    by_iou = sorted(ok, key=lambda r: (r["iou"], r["sample_id"]))
    sections = {"best": by_iou[::-1][:per], "worst": by_iou[:per], "hard": [r for r in by_iou if r["hard"]][:per]}
    for st in sorted({r["scene_type"] for r in ok}):
        sections[f"scene: {st}"] = [r for r in ok if r["scene_type"] == st][:per]
    return sections


def write_report(run_dir, failure_policy: str = "zero", empty_gt_policy: str = "zero", per_section: int = 8) -> dict[str, Path]:
    """Write ``report.md``, ``report.html`` and ``gallery/`` into the run folder; returns their paths."""
    run_dir = Path(run_dir)
    recs = unique_results(run_dir)
    if not recs:
        raise ValueError(f"{run_dir} has no results")
    scores, invalid = scores_of(run_dir)
    rows = breakdown(scores, failure_policy=failure_policy, empty_gt_policy=empty_gt_policy)
    info = json.loads((run_dir / "run.json").read_text()) if (run_dir / "run.json").is_file() else {}
    overall = {"all": rows["all"], "Normal": rows["normal"], "Hard": rows["hard"]}
    scenes = {k.split(":", 1)[1]: v for k, v in rows.items() if k.startswith("scene:")}
    md = [
        f"# PAP evaluation: {run_dir.name}",
        "",
        f"Preset `{info.get('config', {}).get('preset', '?')}`; failure policy `{failure_policy}`, empty-GT policy `{empty_gt_policy}`; "
        f"{len(recs)} samples, {sum(r['failed'] for r in recs)} failed, {len(invalid)} with an unreadable GT (not scored).",
        "",
        "## Overall and Hard / Normal (cf. the paper's Tables 2 and 3)",
        "",
        markdown_table(overall, "subset"),
        "",
        "## Per scene type",
        "",
        markdown_table(scenes, "scene"),
        "",
    ]
    failures = [r for r in recs if r.get("failure")]
    if failures:
        md += ["## Failures", "", "| sample | reason |", "|---|---|"] + [f"| {r['sample_id']} | {str(r['failure'])[:160]} |" for r in failures[:200]] + [""]
    md_path = run_dir / "report.md"
    md_path.write_text("\n".join(md))
    gallery = run_dir / "gallery"
    parts = [f"<!doctype html><meta charset='utf-8'><title>PAP report {html.escape(run_dir.name)}</title>",
             "<style>body{font-family:sans-serif;margin:2em}table{border-collapse:collapse}td,th{border:1px solid #ccc;padding:4px 8px;text-align:right}"
             ".g{display:flex;flex-wrap:wrap;gap:12px}.c{width:320px;font-size:12px}.c img{width:320px}</style>",
             f"<h1>PAP evaluation: {html.escape(run_dir.name)}</h1><p>{html.escape(md[2])}</p><p>Green: ground truth. Red: prediction.</p>"]
    for title, table in (("Overall and Hard / Normal", overall), ("Per scene type", scenes)):
        parts.append(f"<h2>{title}</h2><table><tr><th>subset</th><th>n</th><th>gIoU</th><th>cIoU</th><th>P50</th><th>P50-95</th><th>failed</th></tr>")
        for k, s in table.items():
            parts.append(f"<tr><th>{html.escape(k)}</th><td>{s.n}</td><td>{s.giou:.2f}</td><td>{s.ciou:.2f}</td><td>{s.p50:.2f}</td><td>{s.p50_95:.2f}</td><td>{s.failed}</td></tr>")
        parts.append("</table>")
    for title, items in _gallery_sections(recs, per_section).items():
        parts.append(f"<h2>{html.escape(title)}</h2><div class='g'>")
        for r in items:
            name = _thumb(r, run_dir, gallery)
            img = f"<img src='gallery/{html.escape(name)}' loading='lazy'>" if name else "<em>image unreadable</em>"
            caption = f"IoU {r['iou']:.3f}{' (Hard)' if r['hard'] else ''} &middot; {html.escape(r['question'])} &middot; predicted: {html.escape(r.get('object_name') or '-')}"
            if r.get("failure"):
                caption += f"<br><b>{html.escape(str(r['failure'])[:120])}</b>"
            parts.append(f"<div class='c'>{img}<br>{caption}</div>")
        parts.append("</div>")
    html_path = run_dir / "report.html"
    html_path.write_text("\n".join(parts), encoding="utf-8")
    return dict(markdown=md_path, html=html_path, gallery=gallery)


