"""Files written whole or not at all, and files read so that a failure names the file and the fix.
Every writer goes through `atomic_path` (a folder of files, such as a LeRobotDataset, through
`atomic_dir`): the content goes to `<name>.partial-<pid><suffix>` beside the target (so a writer that
looks at the suffix still sees it) and is renamed onto it once complete, so a reader never sees half a
file and an interrupted writer leaves at most a `.partial-*` file that the next run removes or
overwrites. Every JSON, parquet or torch file is read through `read_json`, `read_parquet` or
`load_blob`, which raise `MissingFileError` for a missing file, `BadFileError` for one that cannot be
read (truncated, corrupt, of another kind) and `UnsafeFileError` for a torch file that needs unpickling,
each naming the file and what to do (one line, vil.core.errors)."""

from __future__ import annotations

import contextlib
import json
import os
import pickle
import re
import shutil
import warnings
import zipfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from vil.core.errors import BadFileError, MissingFileError, UserError

__all__ = [
    "atomic_path",
    "atomic_dir",
    "atomic_write_text",
    "atomic_write_json",
    "atomic_torch_save",
    "atomic_savez",
    "read_json",
    "read_parquet",
    "load_blob",
    "torch_load",
    "UnsafeFileError",
    "REWRITE",
]

# what to do about a file that cannot be read, where the reader knows no more specific fix
REWRITE = "delete it and rerun the command that wrote it"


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


def read_json(path: str | Path, fix: str = REWRITE) -> Any:
    """The JSON value in `path`. Missing: MissingFileError; not JSON (a truncated or hand-edited file):
    BadFileError; both name `path` and `fix`, what to do."""
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise MissingFileError(f"no such file {path}, {fix}") from None
    except UnicodeDecodeError:
        raise BadFileError(f"truncated or corrupt JSON file {path} (not text), {fix}") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as e:
        raise BadFileError(
            f"truncated or corrupt JSON file {path} ({e.msg}: line {e.lineno} column {e.colno}), {fix}"
        ) from None


def read_parquet(
    path: str | Path, columns: list[str] | None = None, fix: str = REWRITE, schema: bool = False
):
    """The parquet table in `path` (a pyarrow Table; `schema=True`: only its schema, nothing read).
    Missing: MissingFileError; not a readable parquet file: BadFileError; both name `path` and `fix`."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    path = Path(path)
    if not path.is_file():
        raise MissingFileError(f"no such file {path}, {fix}")
    try:
        return pq.read_schema(path) if schema else pq.read_table(path, columns=columns)
    except (pa.ArrowException, OSError) as e:
        detail = str(e).split(". ")[0].replace(f"'{path}'", "").strip()
        raise BadFileError(f"truncated or corrupt parquet file {path} ({detail}), {fix}") from None


class UnsafeFileError(UserError, ValueError):
    """A policy/checkpoint file holds more than tensors and plain containers: loading it needs pickle."""


def _is_pickle(path: Path) -> bool:
    """A torch zip archive, or a raw pickle (its PROTO opcode first): a file torch wrote, not noise."""
    with open(path, "rb") as f:
        head = f.read(2)
    return zipfile.is_zipfile(path) or (len(head) == 2 and head[0] == 0x80 and head[1] <= 5)


def torch_load(path: str | Path, weights_only: bool = True) -> Any:
    """`torch.load` onto the CPU, without torch's console note on a file's pickle protocol: the file is
    either read or refused with an error that names it, and the note is noise above that one line."""
    import torch

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="Detected pickle protocol", category=UserWarning)
        return torch.load(path, map_location="cpu", weights_only=weights_only)


def load_blob(path: str | Path, trust_pickle: bool = False, fix: str = REWRITE) -> Any:
    """A torch file read onto the CPU without running code: `torch.load(weights_only=True)` admits
    tensors and plain containers/primitives only. A file that needs more (an old or foreign pickle)
    is refused unless `trust_pickle`, since unpickling it can run any code the file holds. A missing
    file raises MissingFileError, a truncated or corrupt one BadFileError, both naming `path` and `fix`."""
    path = Path(path)
    if not path.is_file():
        raise MissingFileError(f"no such file {path}, {fix}")
    try:
        return torch_load(path)
    except pickle.UnpicklingError as e:
        if not _is_pickle(path):
            raise BadFileError(
                f"truncated or corrupt torch file {path} (not a torch archive), {fix}"
            ) from None
        if trust_pickle:
            return torch_load(path, weights_only=False)
        m = re.search(r"WeightsUnpickler error: ([^.\n]*)", str(e))
        detail = m.group(1).strip() if m else str(e).strip().splitlines()[0]
        raise UnsafeFileError(
            f"{path}: refused to load: it holds objects other than tensors and plain containers "
            f"({detail}), and unpickling such a file can run arbitrary code. Load it only if "
            "you trust where it came from: `trust_pickle=true` (python -m vil.eval ... trust_pickle=true; "
            "load_policy(..., trust_pickle=True))"
        ) from None
    except (RuntimeError, OSError, EOFError, KeyError, ValueError, IndexError) as e:  # torch on damage
        detail = f"{type(e).__name__}: {str(e).split('. ')[0].strip()}"
        raise BadFileError(f"truncated or corrupt torch file {path} ({detail}), {fix}") from None
