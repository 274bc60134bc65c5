"""Fixtures shared by every test module: where the project and the shared data are, and a CLI runner.

Keep this file small: fixtures used by one module live in that module.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from click.testing import CliRunner

REPO_ROOT = Path(__file__).resolve().parent.parent
SCENARIO_DIR = REPO_ROOT / "scenarios"
DATA_DIR = REPO_ROOT / "data"
# real floor maps and recorded data sets ship in the repository (data/maps, data/datasets)
MAPS_DIR = DATA_DIR / "maps"
DATASETS_DIR = DATA_DIR / "datasets"
INTEL_MAP = MAPS_DIR / "intel_lab_gfs.yaml"


@pytest.fixture()
def shared_maps() -> Path:
    """Folder of the real floor maps shipped in ``data/maps``."""
    return MAPS_DIR


@pytest.fixture()
def runner() -> CliRunner:
    return CliRunner()
