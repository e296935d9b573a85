"""Evaluation on PAP-12K and PAP-Synth: datasets, metrics, the resumable runner, reports."""

from .dataset import Sample, load_dataset
from .metrics import SampleScore, Summary, score_mask, summarize

__all__ = ["Sample", "SampleScore", "Summary", "load_dataset", "score_mask", "summarize"]
