"""The layering the README's *Architecture* section names, checked on the source (vil.core.codeshape):
no import circles (function-level imports included), no import up the layers, and no module besides
vil/core/config.py that reads the project's configs by path."""

from __future__ import annotations

from vil.core.codeshape import LAYERS, cycles, import_graph, layer_of, layer_violations


def test_the_import_graph_is_read_and_has_no_circles():
    g = import_graph()
    # the graph is real: known edges are there (a function-level one included)
    assert "vil.models.policy_io" in g["vil.evaluate.job"] and "vil.training.fit" in g["vil.cells.cell"]
    assert "vil.training.runs" in g["vil.training.fit"] and "vil.data.dataset" in g["vil.training.runs"]
    assert cycles(g) == []
    # ... and the circle finder finds one when there is one
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_imports_go_down_the_layers():
    g = import_graph()
    assert all(layer_of(m) < len(LAYERS) for m in g), [m for m in g if layer_of(m) == len(LAYERS)]
    assert layer_violations(g) == []
    assert layer_violations({"vil.sim.env": {"vil.training.fit"}}) == [("vil.sim.env", "vil.training.fit")]
    # an entry point is imported by nothing but the `vil` command and its `python -m` aliases
    users = {m for m, deps in g.items() if any(d.startswith("vil.cli.") for d in deps)}
    assert users <= {"vil", "vil.__main__", "vil.table.__main__"} | {
        m for m in g if layer_of(m) == len(LAYERS) - 1
    }, users


def test_no_two_library_modules_share_a_name_on_different_floors():
    from vil.core.codeshape import name_clashes

    assert name_clashes() == []
    assert name_clashes({"vil.data.episode": set(), "vil.evaluate.episode": set()}) == [
        ["vil.data.episode", "vil.evaluate.episode"]
    ]


def test_only_vil_config_reads_the_projects_configs():
    from vil.core.codeshape import yaml_readers

    assert yaml_readers() == {}
    # the detector sees a reader where there is one
    assert "vil.core.config" in yaml_readers(allowed=())


def test_module_sizes_and_function_level_imports_are_read_from_the_source(tmp_path):
    from vil.core.codeshape import local_imports, module_lines

    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text(
        "import os\n\n\ndef f():\n    import json\n    from os import path\n    return json, path\n"
    )
    (pkg / "b.py").write_text("x = 1\n")
    assert module_lines(pkg) == {"pkg.a": 7, "pkg.b": 1, "pkg": 0}
    assert local_imports(pkg) == {"pkg.a": 2}  # the module-level `import os` is not counted
