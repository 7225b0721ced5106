"""Files written whole or not at all, and torch files read without running code.

Every writer goes through `atomic_path`: the content goes to a temporary name beside the target
(`<name>.partial-<pid><suffix>`, so the writer of a format that looks at the suffix still sees it) and
is renamed onto the target only once complete. A reader never sees half a file, and an interrupted
writer leaves at most a `.partial-*` file that the next run removes or overwrites. A folder of files
(a LeRobotDataset) goes through `atomic_dir` the same way.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import Any

__all__ = [
    "atomic_path",
    "atomic_dir",
    "atomic_write_text",
    "atomic_write_json",
    "atomic_torch_save",
    "atomic_savez",
    "load_blob",
    "UnsafeFileError",
]


@contextlib.contextmanager
def atomic_path(path: str | Path, keep_partial: bool = False) -> Iterator[Path]:
    """`with atomic_path(p) as tmp: write(tmp)`: `tmp` is renamed onto `p` when the block ends
    without an exception; on an exception it is removed (`keep_partial=True`: renamed all the same,
    for logs whose partial content is worth more than none)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{path.stem}.partial-{os.getpid()}{path.suffix}")
    try:
        yield tmp
    except BaseException:
        if tmp.exists():
            if keep_partial:
                os.replace(tmp, path)
            else:
                tmp.unlink()
        raise
    if tmp.exists():
        os.replace(tmp, path)


@contextlib.contextmanager
def atomic_dir(path: str | Path) -> Iterator[Path]:
    """`with atomic_dir(d) as tmp: fill(tmp)`: a folder written whole or not at all. `tmp` is an empty
    `<name>.partial-<pid>` beside `d`, renamed onto `d` when the block ends without an exception and
    removed on one; partial folders of writers no longer running are removed first. `d` must not exist
    (one folder cannot replace another atomically)."""
    path = Path(path)
    if path.exists():
        raise FileExistsError(f"{path} exists: atomic_dir writes a new folder only")
    path.parent.mkdir(parents=True, exist_ok=True)
    for stale in path.parent.glob(f"{path.name}.partial-*"):
        pid = stale.name.rsplit("-", 1)[-1]
        if pid.isdigit() and not _running(int(pid)):
            shutil.rmtree(stale, ignore_errors=True)
    tmp = path.with_name(f"{path.name}.partial-{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    os.rename(tmp, path)


def _running(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        return True
    return True


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write `text` to a temporary name beside `path`, then rename: readers never see half a file."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def atomic_write_json(path: str | Path, obj: Any, indent: int = 2) -> None:
    atomic_write_text(path, json.dumps(obj, indent=indent, default=str))


def atomic_torch_save(obj: Any, path: str | Path) -> None:
    import torch

    with atomic_path(path) as tmp:
        torch.save(obj, tmp)


def atomic_savez(path: str | Path, **arrays: Any) -> None:
    """`np.savez` written whole or not at all (the temporary name keeps the `.npz` suffix)."""
    import numpy as np

    with atomic_path(path) as tmp:
        np.savez(tmp, **arrays)


class UnsafeFileError(ValueError):
    """A policy/checkpoint file holds more than tensors and plain containers: loading it needs pickle."""


def load_blob(path: str | Path, trust_pickle: bool = False) -> Any:
    """A torch file read onto the CPU without running code: `torch.load(weights_only=True)` admits
    tensors and plain containers/primitives only. A file that needs more (an old or foreign pickle)
    is refused unless `trust_pickle`, since unpickling it can run any code the file holds."""
    import pickle

    import torch

    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as e:
        if trust_pickle:
            return torch.load(path, map_location="cpu", weights_only=False)
        m = re.search(r"WeightsUnpickler error: ([^.\n]*)", str(e))
        detail = m.group(1).strip() if m else str(e).strip().splitlines()[0]
        raise UnsafeFileError(
            f"{path}: refused to load: it holds objects other than tensors and plain containers "
            f"({detail}), and unpickling such a file can run arbitrary code. Load it only if "
            "you trust where it came from: `trust_pickle=true` (python -m vil.eval ... trust_pickle=true; "
            "load_policy(..., trust_pickle=True))"
        ) from None
