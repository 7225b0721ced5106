"""The layering the README's *Architecture* section names, checked on the source (vil.codeshape):
no import circles (function-level imports included), no import up the layers, and no module besides
vil/config.py that reads the project's configs by path."""

from __future__ import annotations

from vil.codeshape import LAYERS, cycles, import_graph, layer_of, layer_violations


def test_the_import_graph_is_read_and_has_no_circles():
    g = import_graph()
    # the graph is real: known edges are there (a function-level one included)
    assert "vil.models.policy_io" in g["vil.eval"] and "vil.train" in g["vil.sweep"]
    assert "vil.runs" in g["vil.train"] and "vil.data.dataset" in g["vil.runs"]
    assert cycles(g) == []
    # ... and the circle finder finds one when there is one
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_imports_go_down_the_layers():
    g = import_graph()
    assert all(layer_of(m) < len(LAYERS) for m in g), [m for m in g if layer_of(m) == len(LAYERS)]
    assert layer_violations(g) == []
    assert layer_violations({"vil.sim.env": {"vil.train"}}) == [("vil.sim.env", "vil.train")]


def test_only_vil_config_reads_the_projects_configs():
    from vil.codeshape import yaml_readers

    assert yaml_readers() == {}
    # the detector sees a reader where there is one
    assert "vil.config" in yaml_readers(allowed=())


def test_module_sizes_and_function_level_imports_are_read_from_the_source(tmp_path):
    from vil.codeshape import local_imports, module_lines

    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("import os\n\n\ndef f():\n    import json\n    from os import path\n    return json, path\n")
    (pkg / "b.py").write_text("x = 1\n")
    assert module_lines(pkg) == {"pkg.a": 7, "pkg.b": 1, "pkg": 0}
    assert local_imports(pkg) == {"pkg.a": 2}  # the module-level `import os` is not counted
