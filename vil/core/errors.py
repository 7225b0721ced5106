"""Expected errors print one line, unexpected ones their traceback.
An expected error is one the user can fix: a `UserError` (`ConfigError`, `MissingFileError`,
`BadFileError` and the domain errors derived from them) whose message says what is wrong, which file or
key, and what to do, one of Hydra's composition errors that are the user's (unknown key or option, wrong
type, unparsable override) or an unset `???`. Every entry point's `main` goes through
`@hydra_entry("<config name>")` (for `@hydra.main`) or `@cli` (argparse): an expected error prints one
line on stderr, `error: <message>`, and exits with status 2, any other its traceback with status 1;
`VIL_DEBUG=1` (or a Hydra entry's `verbose=true`) adds the traceback. User guide: docs/architecture.md
(Validation at start-up)."""

from __future__ import annotations

import difflib
import functools
import os
import re
import sys
import traceback
from collections.abc import Callable, Sequence
from typing import Any, NoReturn

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.errors import (
    CompactHydraException,
    ConfigCompositionException,
    InstantiationException,
    MissingConfigException,
    OverrideParseException,
)
from hydra.types import RunMode
from omegaconf import DictConfig
from omegaconf.errors import (
    ConfigAttributeError,
    ConfigKeyError,
    InterpolationToMissingValueError,
    MissingMandatoryValue,
    OmegaConfBaseException,
    ValidationError,
)

from vil.core.config import CONF_DIR

__all__ = [
    "UserError",
    "ConfigError",
    "MissingFileError",
    "BadFileError",
    "expected_message",
    "one_line",
    "cli",
    "hydra_entry",
    "debug_requested",
    "DEBUG_ENV",
    "EXIT_USER_ERROR",
]

DEBUG_ENV = "VIL_DEBUG"
EXIT_USER_ERROR = 2  # argparse's status for a bad command line too


class UserError(Exception):
    """An error the user can fix; its message says what is wrong, which file or key, and what to do."""


class ConfigError(UserError, ValueError):
    """An invalid configuration (a value, an override, a combination of settings), found before
    anything ran or where the setting takes effect."""


class MissingFileError(UserError, FileNotFoundError):
    """A file or folder an input names that is not there."""


class BadFileError(UserError, ValueError):
    """A file that is there but cannot be read: truncated, corrupt, or not of the kind expected."""


def one_line(text: str) -> str:
    """A message of several lines (a list of problems, a library's report) joined into one."""
    out = ""
    for ln in str(text).splitlines():
        ln = ln.strip().removeprefix("- ").strip()
        if not ln:
            continue
        out = ln if not out else out + (" " if out.endswith((":", ";", ",", ".", "?", "!")) else "; ") + ln
    return out


# ------------------------------------------------------------------------------- what is expected
def expected_message(e: BaseException) -> str | None:
    """The one line (without `error: `) an expected error prints, or None for an unexpected one.
    A `hydra.utils.instantiate` failure is judged by the error raised inside the target it called."""
    while isinstance(e, InstantiationException) and e.__cause__ is not None:
        e = e.__cause__
    if isinstance(e, UserError):
        return one_line(str(e))
    if isinstance(e, (MissingMandatoryValue, InterpolationToMissingValueError)):
        key = e.full_key or e.key
        return f"{key} is not set (??? in its config), pass it on the command line: {key}=<value>"
    if isinstance(e, CompactHydraException) and not isinstance(e, InstantiationException):
        return _composition_line(e)
    if isinstance(e, ValueError) and _raised_in_hydra(e):  # e.g. `trainer=5`: a group given a number
        bad = [a for a in sys.argv[1:] if _group_given_a_value(a)]
        return f"{one_line(str(e))}{f' ({bad[0]})' if bad else ''}: a config group takes an option name"
    return None


def _group_given_a_value(override: str) -> bool:
    """`trainer=5`, `+preset=null`: a config group's override whose value is a number or a constant."""
    key, _, value = override.lstrip("+~").partition("=")
    is_group = (CONF_DIR / key.split("@")[0]).is_dir()
    return is_group and re.fullmatch(r"-?[\d.]+(e-?\d+)?|true|false|null", value.lower()) is not None


def _raised_in_hydra(e: BaseException) -> bool:
    """Raised by Hydra's own code (composing the config), not by a job it ran."""
    tb = e.__traceback__
    while tb is not None and tb.tb_next is not None:
        tb = tb.tb_next
    return tb is not None and f"{os.sep}hydra{os.sep}_internal{os.sep}" in tb.tb_frame.f_code.co_filename


def _composition_line(e: CompactHydraException) -> str:
    cause = e.__cause__
    if isinstance(e, MissingConfigException) and e.options and e.missing_cfg_file:
        group, _, option = e.missing_cfg_file.rpartition("/")
        close = difflib.get_close_matches(option, e.options, n=1, cutoff=0.6)
        hint = f"did you mean {group}={close[0]}? " if close else ""
        return (
            f"config group '{group}' has no option '{option}' (no conf/{group}/{option}.yaml), "
            f"{hint}valid choices: {sorted(e.options)}"
        )
    if isinstance(e, ConfigCompositionException) and isinstance(
        cause, (ConfigKeyError, ConfigAttributeError)
    ):
        return _unknown_key_line(e, cause)
    if isinstance(e, ConfigCompositionException) and isinstance(cause, ValidationError):
        key = cause.full_key or cause.key
        what = str(cause).splitlines()[0]
        return f"{one_line(str(e))}: {key}: {what}, pass a value of the key's type"
    if isinstance(e, OverrideParseException):
        return f"cannot parse the override '{e.override}': {one_line(e.message)}"
    text = str(e).split("\nConfig search path:")[0]  # Hydra's list of folders says nothing the user set
    if isinstance(cause, OmegaConfBaseException):
        text += "\n" + str(cause).splitlines()[0]
    return one_line(text)


def _unknown_key_line(e: ConfigCompositionException, cause: OmegaConfBaseException) -> str:
    """`trainer.max_step=5` (no `+`): the key, the override, close matches, the keys at that level."""
    key = str(cause.full_key or cause.key)
    m = re.search(r"use \+(\S+)", str(e))
    override = m.group(1) if m else key
    parent, _, leaf = key.rpartition(".")
    node = cause.parent_node
    if not isinstance(node, DictConfig) or not len(node):
        return f"unknown config key '{key}' (override '{override}'): '{parent}' has no keys; set '{parent}=<value>'"
    valid = sorted(str(k) for k in node.keys())
    close = difflib.get_close_matches(leaf, valid, n=3, cutoff=0.6)
    where = f"under '{parent}'" if parent else "at the top level"
    hint = (
        f"did you mean {' or '.join(repr(f'{parent}.{c}' if parent else c) for c in close)}? "
        if close
        else ""
    )
    return (
        f"unknown config key '{key}' (override '{override}'): no config file under conf/ defines it; "
        f"{hint}valid keys {where}: {valid} (a new key needs '+{override}')"
    )


# -------------------------------------------------------------------------------------- reporting
def _truthy(v: Any) -> bool:
    return str(v).strip().lower() in ("1", "true", "yes", "on")


def debug_requested(argv: Sequence[str] | None = None) -> bool:
    """`VIL_DEBUG=1` in the environment, or a `verbose=true` override on the command line."""
    if _truthy(os.environ.get(DEBUG_ENV, "")):
        return True
    args = sys.argv[1:] if argv is None else argv
    return any(re.fullmatch(r"\+{0,2}verbose=(1|true|yes|on)", a.strip().lower()) for a in args)


def _report(line: str, e: BaseException, debug: bool) -> NoReturn:
    sys.stdout.flush()
    if debug:
        traceback.print_exception(e)
    print(f"error: {line}", file=sys.stderr, flush=True)
    raise SystemExit(EXIT_USER_ERROR)


def cli(main: Callable[..., Any]) -> Callable[..., Any]:
    """`main` with expected errors reported as one line and exit status 2 (see the module doc). Also
    what `hydra_entry` puts around Hydra's `main`: Hydra is told to re-raise (HYDRA_FULL_ERROR) instead
    of printing its own report and hint, so its composition errors arrive here."""

    @functools.wraps(main)
    def wrapped(*args: Any, **kwargs: Any) -> Any:
        before = os.environ.get("HYDRA_FULL_ERROR")
        os.environ["HYDRA_FULL_ERROR"] = "1"
        try:
            return main(*args, **kwargs)
        except Exception as e:
            line = expected_message(e)
            if line is None:
                raise
            _report(line, e, debug_requested())
        finally:
            if before is None:
                os.environ.pop("HYDRA_FULL_ERROR", None)
            else:
                os.environ["HYDRA_FULL_ERROR"] = before

    return wrapped


def _single_run() -> bool:
    return HydraConfig.initialized() and HydraConfig.get().mode == RunMode.RUN


def hydra_entry(config_name: str) -> Callable[[Callable[[DictConfig], Any]], Callable[..., Any]]:
    """`@hydra_entry("train")` on `def main(cfg)`: Hydra's `main` on conf/<config_name>.yaml, wrapped by
    `cli`. Inside a single run an expected error is reported from the job itself, before Hydra would
    print "Error executing job with overrides" above it; in a multirun the job fails as Hydra's jobs
    do (the launcher goes on with the others) and the first failure is reported when the sweep ends."""

    def decorate(task: Callable[[DictConfig], Any]) -> Callable[..., Any]:
        @functools.wraps(task)
        def job(cfg: DictConfig) -> Any:
            try:
                return task(cfg)
            except Exception as e:
                line = expected_message(e)
                if line is None or not _single_run():
                    raise
                _report(line, e, debug_requested() or _truthy(cfg.get("verbose", False)))

        return cli(hydra.main(config_path=str(CONF_DIR), config_name=config_name, version_base="1.3")(job))

    return decorate
