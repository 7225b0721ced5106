"""Every `vil <entry> ...` / `python -m vil.<entry> ...` line of the README and of docs/ composes (each cell of a multirun
too), the top-level `weights=` switch reaches every backbone of every Table I column, and the pages
hold together: the README's test command is what CI runs, its links and docs/'s resolve, every study
is linked from it, and docs/configs.md names every option of the config groups it tables."""

from __future__ import annotations

import itertools
import re
import shlex
from pathlib import Path

import pytest
from hydra.core.override_parser.overrides_parser import OverridesParser

from tests.conftest import compose_config
from vil.core.config import CONF_DIR, group_options

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
DOCS = sorted((ROOT / "docs").glob("*.md"))
# entry point -> its root config (conf/<name>.yaml); a sweep's cells compose the training config
HYDRA_ENTRIES = {
    "train": "train",
    "sweep": "train",
    "collect": "collect",
    "eval": "eval",
    "pretrain": "pretrain",
    "calibrate": "calibrate",
    "export": "export",
}
OTHER_ENTRIES = {
    "table": "argparse (tests/test_table.py runs it)",
    "codeshape": "argparse (tests/test_architecture.py checks what it reports)",
}


def page_commands(page: Path) -> list[tuple[str, list[str]]]:
    """The `vil <entry> ...` and `python -m vil.<entry> ...` lines of a page's indented code blocks:
    (entry, its arguments)."""
    out = []
    for line in page.read_text().splitlines():
        m = re.match(r"^\s{4}(?:python -m vil\.(\w+)|vil (\w+))\s*(.*)$", line)
        if not m:
            continue
        args = shlex.split(m.group(3).split("  #")[0].split(" # ")[0])
        out.append((m.group(1) or m.group(2), [a for a in args if a != "-m"]))
    return out


def readme_commands() -> list[tuple[str, list[str]]]:
    """The commands of the README and of every page of docs/, each once."""
    seen: dict[tuple[str, tuple[str, ...]], tuple[str, list[str]]] = {}
    for entry, args in (c for page in (README, *DOCS) for c in page_commands(page)):
        seen.setdefault((entry, tuple(args)), (entry, args))
    return list(seen.values())


def expand(overrides: list[str]) -> list[list[str]]:
    """The jobs of a multirun: one override list per combination of swept values."""
    parsed = OverridesParser.create().parse_overrides(overrides)
    choices = [
        [f"{o.get_key_element()}={v}" for v in o.sweep_string_iterator()]
        if o.is_sweep_override()
        else [o.input_line]
        for o in parsed
    ]
    return [list(c) for c in itertools.product(*choices)]


def _compose(entry: str, overrides: list[str], tmp: Path):
    return compose_config(entry, [f"paths.root_dir={tmp}", *overrides], return_hydra_config=True)


def test_the_readme_has_commands_of_every_entry():
    assert {"train", "collect", "eval"} <= {e for e, _ in page_commands(README)}
    assert len(DOCS) >= 6, DOCS  # a moved docs/ would leave its commands untested
    entries = {e for e, _ in readme_commands()}
    assert entries <= set(HYDRA_ENTRIES) | set(OTHER_ENTRIES), entries


@pytest.mark.parametrize(
    "entry, args",
    [c for c in readme_commands() if c[0] in HYDRA_ENTRIES],
    ids=[" ".join([e, *a]) for e, a in readme_commands() if e in HYDRA_ENTRIES],
)
def test_readme_command_composes(entry, args, tmp_path):
    from hydra.core.hydra_config import HydraConfig

    for job in expand(args):
        cfg = _compose(HYDRA_ENTRIES[entry], job, tmp_path)
        HydraConfig.instance().set_config(cfg)  # ${hydra:...} interpolations, as in a real job
        _resolve(cfg)
        sweep = cfg.hydra.sweeper.get("params") or {}
        for cell in expand([f"{k}={v}" for k, v in sweep.items()]) if "+sweep=table1" in args else []:
            _resolve(_compose(HYDRA_ENTRIES[entry], [*job, *cell], tmp_path))


def _resolve(cfg) -> None:
    """Every interpolation of the job's config resolves (Hydra's own logging paths aside)."""
    from omegaconf import OmegaConf

    served = OmegaConf.select(cfg, "policy_server.checkpoint") is not None  # a served policy: no run_dir
    for k in cfg:
        if k == "run_dir" and served and OmegaConf.is_missing(cfg, k):
            continue
        if k != "hydra":
            OmegaConf.to_container(cfg[k], resolve=True) if OmegaConf.is_config(cfg[k]) else cfg[k]


def _table1_experiments(tmp: Path) -> list[str]:
    cfg = _compose("train", ["+sweep=table1"], tmp)
    return str(cfg.hydra.sweeper.params.experiment).split(",")


@pytest.mark.parametrize("switch, want", [("imagenet", "imagenet"), ("random", None), (None, "imagenet")])
def test_the_weights_switch_reaches_every_backbone_at_the_paper_preset(switch, want, tmp_path):
    """`make reproduce-table PRESET=paper ARGS=weights=...` composes for all seven columns, and every
    backbone follows the switch (default at the paper preset: imagenet)."""
    from vil.models.policy_io import encoder_config

    experiments = _table1_experiments(tmp_path)
    assert len(experiments) == 7
    for e in experiments:
        ovr = ["+sweep=table1", "preset=paper", f"experiment={e}", *([f"weights={switch}"] if switch else [])]
        enc = encoder_config(_compose("train", ovr, tmp_path))
        sides = [s for s in ("egocentric", "exocentric") if enc.get(s)]
        assert sides and all(enc[s]["weights"] == want for s in sides), (e, enc)


def test_a_side_can_still_set_its_own_weights(tmp_path):
    from vil.models.policy_io import encoder_config

    enc = encoder_config(
        _compose(
            "train", ["experiment=vil", "weights=random", "encoder.exocentric.weights=imagenet"], tmp_path
        )
    )
    assert enc["egocentric"]["weights"] is None and enc["exocentric"]["weights"] == "imagenet"
    quick = encoder_config(_compose("train", ["experiment=act"], tmp_path))  # quick preset: random init
    assert quick["egocentric"]["weights"] is None and quick["exocentric"]["weights"] is None


def test_the_readme_test_command_is_what_ci_runs():
    """CI (.ci/run) runs the README's test command: one `make test` block, and .ci/run runs exactly it."""
    blocks = [ln.strip() for ln in README.read_text().splitlines() if re.match(r"^\s{4}make test\b", ln)]
    assert blocks == ["make test"], blocks
    ci = [ln.strip() for ln in (ROOT / ".ci" / "run").read_text().splitlines()]
    assert "make test" in ci
    assert re.search(r"^test: .*## ", (ROOT / "Makefile").read_text(), re.M)


def test_the_readme_is_short_and_links_every_study():
    lines = README.read_text().splitlines()
    assert len(lines) < 150, f"README.md has {len(lines)} lines; move detail into docs/"
    linked = set(re.findall(r"\]\((experiments/\w+/README\.md)\)", README.read_text()))
    studies = {p.relative_to(ROOT).as_posix() for p in ROOT.glob("experiments/*/README.md")}
    assert studies and studies <= linked, sorted(studies - linked)
    assert {f"docs/{p.name}" for p in DOCS} <= set(re.findall(r"\]\((docs/[\w.]+\.md)\)", README.read_text()))


def _anchor(heading: str) -> str:
    """GitHub's anchor of a Markdown heading: lower case, punctuation dropped, spaces to hyphens."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


@pytest.mark.parametrize("page", [README, *DOCS], ids=lambda p: p.relative_to(ROOT).as_posix())
def test_the_pages_links_resolve(page):
    """Every relative link of the page names a file that exists, and an anchor a heading it has."""
    bad = []
    for target in re.findall(r"\]\(([^)\s]+)\)", page.read_text()):
        if re.match(r"^[a-z]+://", target):
            continue
        path, _, anchor = target.partition("#")
        dest = (page.parent / path).resolve() if path else page
        if not dest.exists():
            bad.append(target)
        elif anchor and dest.suffix == ".md":
            headings = re.findall(r"^#+ (.+)$", dest.read_text(), re.M)
            if anchor not in {_anchor(h) for h in headings}:
                bad.append(target)
    assert not bad, f"{page.name}: links to nothing: {bad}"


CONFIG_GROUPS = [p.relative_to(CONF_DIR).as_posix() for p in sorted(CONF_DIR.rglob("*")) if p.is_dir()]


@pytest.mark.parametrize("group", [g for g in CONFIG_GROUPS if g not in ("hydra",)])
def test_the_configs_page_names_every_option(group):
    """docs/configs.md's table of config groups lists each option file of each group, so a new option
    is documented the day it is added."""
    page = (ROOT / "docs" / "configs.md").read_text()
    missing = [o for o in group_options(group) if f"`{o}`" not in page]
    assert not missing, f"docs/configs.md does not name {group} options {missing}"
