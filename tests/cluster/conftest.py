"""Fixtures of the cluster tests: tiny synthetic recordings, light settings, a real LocalCluster."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from handviz.cluster.driver import fit_recordings
from handviz.cluster.engines import LocalEngine
from handviz.depth.recordings import save_recording
from handviz.depth.synthetic import synthesize
from handviz.fitting.settings import FitSettings

#: a small global search, so that each chunk's first frame is quick
LIGHT = FitSettings().replace(
    swarm={"particles": 8, "generations": 3},
    hybrid={"rigid_keep": 16},
    search={"search_points": 100},
    observation={"max_points": 200},
)
FRAMES = 10
CHUNK = {"chunk_frames": 5, "overlap": 2}


def write_recording(path: Path, motion: str, seed: int, frames: int = FRAMES) -> Path:
    rec = synthesize(motion, frames, seed=seed)
    return save_recording(path, rec["depth"], rec["intrinsics"], rec["timestamps"], rec["theta"])


@pytest.fixture(scope="session")
def recordings(tmp_path_factory) -> list[Path]:
    folder = tmp_path_factory.mktemp("recordings")
    return [
        write_recording(folder / "fist.npz", "open_to_fist", 0),
        write_recording(folder / "pinch.npz", "pinch", 1),
    ]


def outs_for(folder: Path, recordings: list[Path]) -> list[Path]:
    return [folder / f"{r.stem}.fits.json" for r in recordings]


def comparable(path: Path) -> list[dict]:
    """The frames of a fit file without their timings (which differ from run to run)."""
    frames = json.loads(Path(path).read_text())["frames"]
    return [{k: v for k, v in f.items() if k != "time_ms"} for f in frames]


@pytest.fixture(scope="session")
def local_reference(recordings, tmp_path_factory) -> dict[str, list[dict]]:
    """The local engine's fit files of ``recordings`` (chunked as CHUNK), by recording stem."""
    folder = tmp_path_factory.mktemp("local")
    outs = outs_for(folder, recordings)
    engine = LocalEngine(workers=2)
    try:
        report = fit_recordings(recordings, outs, engine, settings=LIGHT, **CHUNK)
    finally:
        engine.close()
    assert [o.status for o in report.outcomes] == ["fitted", "fitted"]
    return {r.stem: comparable(o) for r, o in zip(recordings, outs, strict=True)}


@pytest.fixture(scope="module")
def dask_cluster():
    distributed = pytest.importorskip("distributed")
    cluster = distributed.LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address="127.0.0.1:0",
    )
    yield cluster
    cluster.close()
