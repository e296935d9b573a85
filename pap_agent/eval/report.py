"""What a run is and how it scored: the header every table carries, report.md, and report.html with a gallery.

Every score a person reads (``pap eval``, ``pap eval score``, the reports)
comes with `run_header`: the preset and its overrides, the backends,
the failure and empty-GT policies (and where each came from), the sample
counts (results, failed, errored), the dataset and the code, and in large
letters when oracles answered (a ceiling, not a result) or when the run
mixes setups. The HTML report is the markdown report rendered by the
``markdown`` package, plus a gallery of cards (ground truth outlined in
green, the prediction tinted and outlined in magenta).
"""

from __future__ import annotations

import html
import re
from collections import Counter
from pathlib import Path

from panogeo.io import read_image

from ..imaging import PanoramaSource, draw_mask, resize
from . import provenance
from .metrics import breakdown, markdown_table
from .policies import policies_of
from .runner import failure_text, read_run_info, scores_of, unique_results

THUMB_W = 640
GT_COLOR = (40, 220, 60)
PRED_COLOR = (255, 0, 255)
_MD_SPECIAL = re.compile(r"([\\`*_{}\[\]|])")


def md_text(text) -> str:
    """User text (questions, names, messages) made inert for markdown and the HTML it renders to."""
    return _MD_SPECIAL.sub(r"\\\1", html.escape(str(text), quote=False)).replace("\n", " ")


def _config_overrides(config: dict) -> dict:
    """``{option: (run's value, preset's value)}`` for the options that differ from the run's preset."""
    from ..config import PRESETS

    preset = PRESETS.get(config.get("preset", ""))
    if preset is None:
        return {}
    base = preset.to_dict()
    return {k: (v, base.get(k, "<absent>")) for k, v in config.items() if base.get(k, "<absent>") != v}


def _oracle_text(oracle: dict) -> str:
    mode = oracle.get("mode", "none")
    if mode == "none":
        return "none"
    if oracle.get("drop_rate"):
        err = f"error model: a cell holding < {oracle.get('drop_fraction')} of the object is left out with probability {oracle.get('drop_rate')}"
    else:
        err = "no error model"
    who = "VLM, detector and segmenter" if mode == "all" else "VLM"
    return f"{mode} ({who} answer from the ground truth; {err})"


def _method_text(identity: dict) -> str:
    """The run's method for people: ``pap``, or a baseline with the image size it was sent."""
    m = identity.get("method") or {"name": "pap (no method recorded: a run from before methods)"}
    text = str(m.get("name", "?"))
    if m.get("size"):
        text += f" (the ERP resized to {m['size']}x{m['size']})" if isinstance(m["size"], int) else f" (the ERP resized to {m['size']})"
    if m.get("grounder"):
        text += f", grounding by {m['grounder']} in the gaze views"
    return text


def header_facts(run_dir: Path, info: dict, records: list[dict], fp: str, egp: str, fp_src: str, egp_src: str) -> dict:
    """The facts of `run_header` as data: banners and ``(label, text)`` rows."""
    identity = info.get("identity") or {}
    config = identity.get("config", {})
    oracle = identity.get("oracle", {"mode": "unrecorded"})
    banners = []
    if oracle.get("mode") in ("vlm", "all"):
        who = "the VLM, detector and segmenter" if oracle["mode"] == "all" else "the VLM"
        banners.append(("oracle", "ORACLE RUN: NOT A MODEL RESULT", f"{who[0].upper()}{who[1:]} answered from the ground truth. These numbers are a ceiling of the pipeline, not the result of any model."))
    keys = {r.get("identity") for r in records if r.get("identity")}
    allowed = [d for e in info.get("invocations", []) for d in e.get("mismatch_allowed", [])] + info.get("merge_mismatch_allowed", [])
    if len(keys) > 1 or allowed:
        banners.append(("mixed", "MIXED RUN: RESULTS FROM DIFFERENT SETUPS", f"{len(keys)} setups among the results; differences allowed by --allow-mismatch: " + ("; ".join(allowed[:6]) or "see run.json")))
    overrides = _config_overrides(config)
    results = [r for r in records if not r.get("errored")]
    errored = [r for r in records if r.get("errored")]
    failed = sum(bool(r.get("failed")) for r in results)
    kinds = Counter((r.get("failure") or {}).get("kind", "?") if isinstance(r.get("failure"), dict) else "?" for r in errored)
    samples = f"{len(results)} results ({failed} failed: {'excluded' if fp == 'exclude' else 'counted as IoU 0'} under this policy)"
    if errored:
        samples += f"; {len(errored)} errored ({', '.join(f'{k}: {n}' for k, n in sorted(kinds.items()))}): not results, not scored; rerunning the same 'pap eval' redoes them"
    backends = provenance.summarize_identity(identity)
    sel = [e.get("selection", {}) for e in info.get("invocations", []) if e.get("selection")]
    ds = identity.get("dataset", {})
    dataset = f"{sel[-1].get('dataset') if sel else '?'} ({ds.get('samples', '?')} samples, fingerprint {str(ds.get('sha256', '?'))[:12]})"
    if info.get("merged_from"):
        dataset += f"; merged from {len(info['merged_from'])} shards"
    versions = identity.get("versions", {})
    commit = (identity.get("git") or {}).get("commit")
    dirty = any(e.get("git_dirty") for e in info.get("invocations", []))
    code = f"commit {commit[:10] if commit else 'unknown (not a git checkout)'}{' with uncommitted changes' if dirty else ''}; " + ", ".join(f"{k} {versions[k]}" for k in ("python", "panogeo", "jax", "torch", "transformers") if versions.get(k))
    rows = [
        ("run", str(run_dir)),
        ("method", _method_text(identity)),
        ("preset", str(config.get("preset", "?"))),
        ("overrides of the preset", ", ".join(f"{k}={v!r} (preset: {b!r})" for k, (v, b) in overrides.items()) or "none"),
        ("VLM", backends["vlm"]),
        ("detector", backends["detector"]),
        ("segmenter", backends["segmenter"]),
        ("oracle", _oracle_text(oracle)),
        ("failure policy", f"{fp} (from {fp_src})"),
        ("empty-GT policy", f"{egp} (from {egp_src})"),
        ("samples", samples),
        ("dataset", dataset),
        ("code", code),
    ]
    return dict(banners=banners, rows=rows)


def run_header(run_dir: Path, info: dict, records: list[dict], fp: str, egp: str, fp_src: str, egp_src: str, style: str = "markdown") -> list[str]:
    """The lines that state what a table's numbers are (module docstring); ``style`` is ``"markdown"`` or ``"text"``."""
    facts = header_facts(run_dir, info, records, fp, egp, fp_src, egp_src)
    lines: list[str] = []
    if style == "text":
        for _, title, text in facts["banners"]:
            bar = "=" * 78
            lines += [bar, f"  {title}", f"  {text}", bar]
        width = max(len(k) for k, _ in facts["rows"])
        lines += [f"{k.rjust(width)}: {v}" for k, v in facts["rows"]]
        return lines
    for cls, title, text in facts["banners"]:
        lines += [f"## ⚠ {title} {{: .{cls} }}", "", md_text(text), ""]
    lines += ["| about this run | |", "|---|---|"] + [f"| {md_text(k)} | {md_text(v)} |" for k, v in facts["rows"]]
    return lines


def _thumb(rec: dict, run_dir: Path, out: Path) -> str | None:
    """The prediction (magenta) and the GT (green outline) over the panorama, 640 px wide; returns the file name."""
    name = f"{rec['sample_id']}.jpg"
    path = out / name
    if path.is_file():
        return name
    try:
        img = PanoramaSource(rec["image"]).at_width(THUMB_W)
        img = resize(img, THUMB_W, THUMB_W // 2)
        if rec.get("mask_file"):
            img = draw_mask(img, read_image(run_dir / rec["mask_file"], "L") > 127, PRED_COLOR, alpha=0.45, thickness=2)
        img = draw_mask(img, read_image(rec["mask"], "L") > 127, GT_COLOR, alpha=0.0, thickness=2)
    except (ValueError, OSError):
        return None
    from PIL import Image

    out.mkdir(parents=True, exist_ok=True)
    Image.fromarray(img).save(path, quality=85)
    return name


def _gallery_sections(recs: list[dict], per: int) -> dict[str, list[dict]]:
    ok = [r for r in recs if not r.get("errored") and r.get("gt_pixels") is not None]
    by_iou = sorted(ok, key=lambda r: (r["iou"], r["sample_id"]))
    sections = {"best": by_iou[::-1][:per], "worst": by_iou[:per], "hard": [r for r in by_iou if r["hard"]][:per]}
    for st in sorted({r["scene_type"] for r in ok}):
        sections[f"scene: {st}"] = [r for r in ok if r["scene_type"] == st][:per]
    return sections


def _failure_table(title: str, recs: list[dict], note: str) -> list[str]:
    if not recs:
        return []
    lines = [f"## {title}", "", note, "", "| sample | kind | stage | message |", "|---|---|---|---|"]
    for r in recs[:200]:
        f = r.get("failure")
        kind, stage, message = (f.get("kind", "?"), f.get("stage", "?"), f.get("message", "")) if isinstance(f, dict) else ("?", "?", str(f))
        lines.append(f"| {md_text(r['sample_id'])} | {md_text(kind)} | {md_text(stage)} | {md_text(message)} |")
    if len(recs) > 200:
        lines.append(f"| ... | | | {len(recs) - 200} more in results.jsonl |")
    return lines + [""]


CSS = """
body{font-family:system-ui,sans-serif;margin:2em auto;max-width:1400px;padding:0 1em;color:#222}
table{border-collapse:collapse;margin:.5em 0 1.5em}td,th{border:1px solid #ccc;padding:4px 8px;vertical-align:top}
td{overflow-wrap:break-word;max-width:60em}td:last-child{overflow-wrap:anywhere}th{background:#f3f3f3}
h2.oracle,h2.mixed{font-size:2.2em;color:#fff;background:#b00020;padding:.5em .7em;border-radius:6px;letter-spacing:.03em}
h2.mixed{background:#8a4b00}
.g{display:grid;grid-template-columns:repeat(auto-fill,minmax(300px,1fr));gap:14px}
.c{border:1px solid #ccc;border-radius:6px;padding:8px;font-size:13px;min-width:0;overflow-wrap:anywhere;word-break:break-word;background:#fafafa}
.c img{width:100%;height:auto;display:block;border-radius:3px}.c .f{color:#b00020}
.c details{margin-top:4px}.c summary{cursor:pointer}
"""


def write_report(run_dir, failure_policy: str | None = None, empty_gt_policy: str | None = None, per_section: int = 8) -> dict[str, Path]:
    """Write ``report.md``, ``report.html`` and ``gallery/`` into the run folder; returns their paths.

    The policies default to the run's config (failure) and the authors' ``zero`` (empty GT).
    """
    import markdown

    run_dir = Path(run_dir)
    info = read_run_info(run_dir)
    recs = unique_results(run_dir)
    if not recs:
        raise ValueError(f"{run_dir} has no results")
    fp, egp, fp_src, egp_src = policies_of(info, failure_policy, empty_gt_policy)
    scores, errored = scores_of(run_dir)
    rows = breakdown(scores, failure_policy=fp, empty_gt_policy=egp)
    overall = {"all": rows["all"], "Normal": rows["normal"], "Hard": rows["hard"]}
    scenes = {md_text(k.split(":", 1)[1]): v for k, v in rows.items() if k.startswith("scene:")}
    md = [f"# PAP evaluation: {md_text(run_dir.name)}", ""] + run_header(run_dir, info, recs, fp, egp, fp_src, egp_src) + [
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
    md += _failure_table("Failures of the method", [r for r in recs if not r.get("errored") and r.get("failed")], f"Results with an empty mask, scored by the failure policy (`{fp}`).")
    md += _failure_table("Errored samples", errored, "Infrastructure or input errors: not results, not scored; rerunning the same `pap eval` command redoes them.")
    md_path = run_dir / "report.md"
    md_path.write_text("\n".join(md) + "\n", encoding="utf-8")
    gallery = run_dir / "gallery"
    body = markdown.markdown("\n".join(md), extensions=["tables", "attr_list"])
    parts = [f"<!doctype html><html lang='en'><meta charset='utf-8'><title>PAP report {html.escape(run_dir.name)}</title><style>{CSS}</style>", body,
             "<h2>Gallery</h2><p>Green outline: ground truth. Magenta: the prediction.</p>"]
    for title, items in _gallery_sections(recs, per_section).items():
        parts.append(f"<h3>{html.escape(title)}</h3><div class='g'>")
        for r in items:
            name = _thumb(r, run_dir, gallery)
            img = f"<img src='gallery/{html.escape(name)}' alt='{html.escape(r['sample_id'])}'>" if name else "<em>image unreadable</em>"
            name_text = r.get("object_name") or "-"
            shown = name_text if len(name_text) <= 80 else name_text[:77] + "..."
            caption = f"<b>IoU {r['iou']:.3f}</b>{' (Hard)' if r['hard'] else ''} &middot; {html.escape(r['question'])}<br>predicted: <span title='{html.escape(name_text)}'>{html.escape(shown)}</span> &middot; <code>{html.escape(r['sample_id'])}</code>"
            if r.get("failed"):
                text = failure_text(r.get("failure"))
                caption += f"<div class='f'>{html.escape(text)}</div>" if len(text) <= 160 else f"<details class='f'><summary>{html.escape(text[:150])}...</summary>{html.escape(text)}</details>"
            parts.append(f"<div class='c'>{img}{caption}</div>")
        parts.append("</div>")
    html_path = run_dir / "report.html"
    html_path.write_text("\n".join(parts) + "\n</html>\n", encoding="utf-8")
    return dict(markdown=md_path, html=html_path, gallery=gallery)
