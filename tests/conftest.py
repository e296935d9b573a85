"""Shared test helpers: the read-only fixtures folder beside the project root."""

from __future__ import annotations

import os
from pathlib import Path

# Tests never touch the network: model code loads only what the tests saved.
os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("TRANSFORMERS_OFFLINE", "1")
# `pap` commands run in-process must not write JAX's compilation cache into the user's cache folder.
os.environ.setdefault("PANOGEO_COMPILATION_CACHE", "off")

import pytest



def pytest_configure(config):
    config.addinivalue_line("markers", "slow: minutes of CPU (a Ray cluster on this machine); deselect with -m 'not slow'")


FIXTURES = Path(__file__).resolve().parents[1].parent / "shared" / "fixtures"


@pytest.fixture(scope="session")
def fixtures_dir() -> Path:
    """``../shared/fixtures``; tests that need it skip when it is absent."""
    if not FIXTURES.is_dir():
        pytest.skip(f"fixtures folder {FIXTURES} is absent (plain clone): skipping fixture-based test")
    return FIXTURES


def fixture_file(fixtures_dir: Path, name: str) -> Path:
    p = fixtures_dir / name
    if not p.is_file():
        pytest.skip(f"fixture {name} is absent")
    return p
