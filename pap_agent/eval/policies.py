"""The scoring policies of a run: their flags and where each value came from.

Shared by ``pap eval score`` / ``pap eval report`` (`pap_agent.eval.commands`)
and the report writer (`pap_agent.eval.report`); it imports neither.
"""

from __future__ import annotations

import argparse


def add_policy_flags(p: argparse.ArgumentParser) -> None:
    """Add ``--failure-policy`` and ``--empty-gt-policy`` (both default to ``None``: see `policies_of`)."""
    p.add_argument("--failure-policy", choices=["zero", "exclude"], help="failed samples: count as IoU 0 (zero) or drop them (exclude, the authors' script); default: the run's config (its preset's failure_policy)")
    p.add_argument("--empty-gt-policy", choices=["zero", "one", "exclude"], help="empty GT: IoU 0 (zero, default: the authors), 1 if the prediction is empty too (one: LISA), or drop (exclude)")


def policies_of(info: dict, failure_policy: str | None, empty_gt_policy: str | None) -> tuple[str, str, str, str]:
    """``(failure_policy, empty_gt_policy, where each came from)``: flags first, else the run's config / the authors' default.

    ``info`` is the run's ``run.json`` (`pap_agent.eval.runner.read_run_info`).
    """
    config = (info.get("identity") or {}).get("config", {})
    if failure_policy:
        fp, fp_src = failure_policy, "--failure-policy"
    else:
        fp = config.get("failure_policy", "zero")
        fp_src = f"the run's config, preset {config.get('preset', '?')}"
    egp, egp_src = (empty_gt_policy, "--empty-gt-policy") if empty_gt_policy else ("zero", "the default, as the authors' script")
    return fp, egp, fp_src, egp_src
