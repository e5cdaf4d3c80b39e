"""What the repository keeps: no pickle (every tracked ``.pt`` loads with ``weights_only=True``, no
SB3 zip, no normaliser ``.pkl``), the pilots' episode rows as gzipped CSV, and tracked files under
80 MiB, so that a layout change cannot break a committed result and a clone stays small."""

import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
BUDGET_BYTES = 80 * 2**20  # 80 MiB


def tracked() -> list[Path]:
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    out = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    return [ROOT / name for name in out.split("\0") if name and (ROOT / name).is_file()]


def test_no_pickle_is_tracked():
    pickles = [p.relative_to(ROOT) for p in tracked() if p.suffix in (".zip", ".pkl", ".pickle")]
    assert not pickles, f"pickled files are tracked: {pickles[:5]}"


def test_every_tracked_tensor_file_loads_without_unpickling_objects():
    import torch

    files = [p for p in tracked() if p.suffix == ".pt"]
    assert files, "the shipped policies are .pt files"
    for path in files:
        torch.load(path, map_location="cpu", weights_only=True)  # raises on anything but tensors and containers


def test_tracked_files_fit_the_budget():
    total = sum(p.stat().st_size for p in tracked())
    assert total < BUDGET_BYTES, f"tracked files hold {total / 2**20:.1f} MiB, over the 80 MiB budget"


EPISODE_COLUMNS = {"method", "run", "seed", "observation_rate", "exploration_rate"}


def test_pilot_episode_rows_are_gzipped_tables_that_pandas_reads():
    import pandas as pd

    def header(path: Path) -> set[str]:
        with path.open() as f:
            return set(f.readline().strip().split(","))

    files = tracked()
    plain = [p.relative_to(ROOT) for p in files if p.suffix == ".csv" and "pilots" in p.parts
             and EPISODE_COLUMNS <= header(p)]
    assert not plain, f"pilot episode rows are committed gzipped (gzip -9n FILE): {plain[:5]}"
    packed = [p for p in files if p.name.endswith(".csv.gz")]
    assert packed, "the pilots' episode rows are .csv.gz files"
    for path in packed:
        rows = pd.read_csv(path)
        assert len(rows) and EPISODE_COLUMNS <= set(rows.columns), path.relative_to(ROOT)
