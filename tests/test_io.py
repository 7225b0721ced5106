"""Writes whole or not at all (vil.core.io): what a reader finds after a writer fails, is killed, or succeeds."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from vil.core.io import atomic_dir, atomic_path, atomic_savez, atomic_write_json, atomic_write_text


def test_a_failed_write_leaves_the_old_file_and_no_partial(tmp_path):
    f = tmp_path / "sub" / "result.json"
    atomic_write_json(f, {"status": "done"})  # the parent folder is made
    with pytest.raises(RuntimeError, match="boom"):
        with atomic_path(f) as tmp:
            assert tmp.suffix == ".json" and tmp.parent == f.parent and str(os.getpid()) in tmp.name
            tmp.write_text('{"status": "ha')
            raise RuntimeError("boom")
    assert f.read_text() == '{\n  "status": "done"\n}' and sorted(p.name for p in f.parent.iterdir()) == [
        "result.json"
    ]
    # a log keeps what it had when its writer failed
    log = tmp_path / "train.log"
    with pytest.raises(KeyboardInterrupt):
        with atomic_path(log, keep_partial=True) as tmp:
            tmp.write_text("step 1\nstep 2\n")
            raise KeyboardInterrupt
    assert log.read_text() == "step 1\nstep 2\n"
    # a block that writes nothing leaves nothing (and raises nothing)
    with atomic_path(tmp_path / "never.txt"):
        pass
    assert not (tmp_path / "never.txt").exists()
    atomic_savez(tmp_path / "a.npz", x=np.arange(3))
    assert np.load(tmp_path / "a.npz")["x"].tolist() == [0, 1, 2]


def test_a_folder_appears_whole_and_a_dead_writers_partial_is_swept(tmp_path):
    dead = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True
    )
    stale = tmp_path / f"ds.partial-{int(dead.stdout)}"  # a writer that no longer runs
    live = tmp_path / f"ds.partial-{os.getppid()}"  # one that still does: left alone
    for d in (stale, live):
        d.mkdir()
        (d / "half.parquet").write_bytes(b"x")
    with pytest.raises(ValueError, match="fill failed"):
        with atomic_dir(tmp_path / "ds") as tmp:
            (tmp / "data.parquet").write_bytes(b"y")
            raise ValueError("fill failed")
    assert not (tmp_path / "ds").exists() and not stale.exists() and live.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == [live.name]
    with atomic_dir(tmp_path / "ds") as tmp:
        (tmp / "data.parquet").write_bytes(b"y")
        assert not (tmp_path / "ds").exists()  # invisible until the block ends
    assert (tmp_path / "ds" / "data.parquet").read_bytes() == b"y"
    with pytest.raises(FileExistsError, match="writes a new folder only"):
        with atomic_dir(tmp_path / "ds"):
            pass
    atomic_write_text(tmp_path / "ds" / "README", "kept")
    assert (tmp_path / "ds" / "README").read_text() == "kept"


def test_an_unreadable_file_names_itself_and_the_fix(tmp_path):
    """JSON, parquet and torch reads (vil.core.io): a missing, truncated or foreign file raises the expected
    error type (vil.core.errors: one line at the command line) with the file and what to do."""
    import pickle

    import torch

    from vil.core.errors import BadFileError, MissingFileError
    from vil.core.io import UnsafeFileError, load_blob, read_json, read_parquet

    (tmp_path / "m.json").write_text('{"episodes": [{"file": "episode_0.hdf5"}, ')
    with pytest.raises(
        BadFileError, match=r"truncated or corrupt JSON file .*m\.json \(.* line 1 column 43\), rerun"
    ):
        read_json(tmp_path / "m.json", "rerun it")
    with pytest.raises(MissingFileError, match=r"no such file .*gone\.json, delete it and rerun the command"):
        read_json(tmp_path / "gone.json")  # the default fix
    (tmp_path / "t.parquet").write_bytes(b"PAR1 cut short")
    with pytest.raises(BadFileError, match=r"truncated or corrupt parquet file .*t\.parquet \(.*magic bytes"):
        read_parquet(tmp_path / "t.parquet", schema=True)
    torch.save({"w": torch.zeros(1000)}, tmp_path / "p.pt")
    whole = (tmp_path / "p.pt").read_bytes()
    for cut in (
        100,
        len(whole) // 2,
    ):  # torch says "central directory" for one, "Invalid argument" for the other
        (tmp_path / "p.pt").write_bytes(whole[:cut])
        with pytest.raises(BadFileError, match=r"truncated or corrupt torch file .*p\.pt \(.*\), copy it"):
            load_blob(tmp_path / "p.pt", fix="copy it again")
    (tmp_path / "noise.pt").write_bytes(bytes(range(1, 256)) * 8)
    with pytest.raises(BadFileError, match="not a torch archive"):
        load_blob(tmp_path / "noise.pt")
    (tmp_path / "old.pt").write_bytes(pickle.dumps({"w": os.path.join}))  # a pickle: refused, not "corrupt"
    with pytest.raises(UnsafeFileError, match="trust_pickle"):
        load_blob(tmp_path / "old.pt")
