"""The `vil` command: every entry point behind one command, the same Hydra job (log names, output
folders) however it is started, and a one-line error for an unknown command."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from vil.cli import COMMANDS, main


def _job_name(cmd: list[str], tmp_path) -> str:
    out = subprocess.run([*cmd, "--cfg", "hydra"], capture_output=True, text=True, cwd=tmp_path, timeout=120)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    i = lines.index("  job:")
    return lines[i + 1].split(":", 1)[1].strip()


def test_every_command_names_an_entry_point_with_a_main():
    import importlib

    for name, (module, _) in COMMANDS.items():
        assert callable(importlib.import_module(module).main), name


@pytest.mark.parametrize("entry", ["train", "eval"])
def test_hydra_job_name_does_not_depend_on_how_the_command_is_started(entry, tmp_path):
    vil = shutil.which("vil", path=str(Path(sys.executable).parent))
    starts = [[sys.executable, "-m", f"vil.{entry}"], [sys.executable, "-m", f"vil.cli.{entry}"],
              [sys.executable, "-m", "vil", entry]]  # fmt: skip
    if vil:  # the installed console script (pyproject's [project.scripts])
        starts.append([vil, entry])
    names = {_job_name(s, tmp_path) for s in starts}
    assert names == {entry}, names


def test_an_unknown_command_is_one_line_and_exit_2(capsys):
    with pytest.raises(SystemExit) as e:
        main(["trian"])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: unknown command 'trian'") and "train" in err[0]


def test_help_lists_every_command(capsys):
    main(["--help"])
    out = capsys.readouterr().out
    assert all(f"  {name}" in out for name in COMMANDS)
