"""The package's imports point one way: no module imports, even inside a function, a module that imports it back."""

import ast
import re
from pathlib import Path

import sb3_xddpg

PACKAGE = Path(sb3_xddpg.__file__).parent


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports_of(path: Path) -> set[str]:
    """:return: The sb3_xddpg modules ``path`` imports, wherever the import statement is."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("sb3_xddpg"):
            found.add(node.module)
        elif isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names if alias.name.startswith("sb3_xddpg"))
    return found


def test_the_import_graph_has_no_circle():
    graph = {module_name(path): imports_of(path) for path in PACKAGE.rglob("*.py")}
    # A package's __init__ re-exports its modules: importing "sb3_xddpg.common.evaluation" means its __init__.
    graph = {module: {target for target in targets if target in graph} for module, targets in graph.items()}
    assert "sb3_xddpg.common.evaluation.rollout" in graph and "sb3_xddpg.xddpg.xddpg" in graph

    state: dict[str, str] = {}

    def visit(module: str, path: list[str]) -> None:
        if state.get(module) == "done":
            return
        assert state.get(module) != "open", "import circle: " + " -> ".join([*path, module])
        state[module] = "open"
        for target in sorted(graph[module]):
            # A module imports its own package's __init__ when it imports a sibling through it; that edge is the
            # package's own business unless the __init__ imports the module back (which visit() then reports).
            if module.startswith(target + ".") and module not in graph[target]:
                continue
            visit(target, [*path, module])
        state[module] = "done"

    for module in sorted(graph):
        visit(module, [])


# The layers of docs/architecture.md, bottom first: a module imports from its own layer (its own subpackage only)
# or the layers below it.
LAYERS = [
    ("sb3_xddpg.version", "sb3_xddpg.common"),
    ("sb3_xddpg.ga", "sb3_xddpg.aetd3"),
    ("sb3_xddpg.aeddpg", "sb3_xddpg.xtd3"),
    ("sb3_xddpg.xddpg",),
    ("sb3_xddpg",),
    ("sb3_xddpg.study", "sb3_xddpg.zoo", "sb3_xddpg.cli", "sb3_xddpg.quickstart"),
    ("sb3_xddpg.__main__",),  # python -m sb3_xddpg: the cli
]


def layer_of(module: str) -> tuple[int, str]:
    """:return: The module's layer and the part of the package it belongs to (its entry in LAYERS)"""
    for index, parts in enumerate(LAYERS):
        for part in parts:
            if module == part or (part != "sb3_xddpg" and module.startswith(part + ".")):
                return index, part
    raise AssertionError(f"{module} is in no layer of LAYERS: add it (and to docs/architecture.md)")


def test_imports_point_down_the_layers():
    for path in PACKAGE.rglob("*.py"):
        module = module_name(path)
        level, part = layer_of(module)
        for target in imports_of(path):
            target_level, target_part = layer_of(target)
            assert target_level < level or target_part == part, f"{module} imports {target}: up or sideways"


def test_the_architecture_table_lists_every_common_module_in_import_order():
    # docs/architecture.md's table lists common/'s modules so that each imports only modules above it.
    table = (PACKAGE.parent / "docs" / "architecture.md").read_text()
    rows = re.findall(r"^\| `(common/[\w/]+)\.py` \|", table, re.MULTILINE)
    listed = ["sb3_xddpg." + row.replace("/", ".") for row in rows]
    found = {module_name(path) for path in (PACKAGE / "common").rglob("*.py") if path.name != "__init__.py"}
    assert sorted(listed) == sorted(found), "docs/architecture.md's table and common/ differ"
    for index, module in enumerate(listed):
        path = PACKAGE.parent / (module.replace(".", "/") + ".py")
        below = {target for target in imports_of(path) if target.startswith("sb3_xddpg.common.")}
        below = {target for target in below if target != "sb3_xddpg.common.evaluation"}  # its __init__: the package
        assert below <= set(listed[:index]), f"{module} imports {sorted(below - set(listed[:index]))}, listed below it"


def test_the_wheel_lists_every_subpackage():
    # pyproject.toml names the packages one by one (zoo_configs/ is mapped in): a new subpackage must be added there,
    # or the wheel ships without it (an editable install would not notice).
    import tomllib

    with open(PACKAGE.parent / "pyproject.toml", "rb") as file:
        listed = set(tomllib.load(file)["tool"]["setuptools"]["packages"])
    found = {module_name(init) for init in PACKAGE.rglob("__init__.py")}
    assert found - listed == set(), "add them to [tool.setuptools] packages in pyproject.toml"


def test_every_constructor_parameter_is_documented_once_in_order_and_the_shared_ones_alike():
    import inspect
    import re

    from sb3_xddpg import AEDDPG, AETD3, GA, XDDPG, XTD3
    from sb3_xddpg.common.checks import GA_ARGUMENTS

    shared = {}
    for cls in (GA, XTD3, XDDPG, AETD3, AEDDPG):
        doc = inspect.getdoc(cls)
        assert ".. GA parameters" not in doc
        documented = re.findall(r"^:param (\w+):((?:.|\n    )*)", doc, re.MULTILINE)
        assert [name for name, _ in documented] == [n for n in inspect.signature(cls.__init__).parameters if n != "self"]
        for name, text in documented:
            if name in GA_ARGUMENTS:
                assert shared.setdefault(name, text) == text, f"{cls.__name__}'s {name} differs"
    assert set(shared) == set(GA_ARGUMENTS)


def test_the_architecture_doc_gives_each_algorithm_its_bases_and_its_mro():
    # docs/architecture.md's class table and MRO list are read by newcomers as the code: they must be the code's.
    from abc import ABC

    import sb3_xddpg
    from sb3_xddpg.common.evolution import EvolutionaryAlgorithm
    from sb3_xddpg.common.loading import CheckedLoadMixin
    from sb3_xddpg.common.persistence import AtomicSaveMixin

    doc = (PACKAGE.parent / "docs" / "architecture.md").read_text()
    classes = {cls.__name__: cls for cls in (AtomicSaveMixin, CheckedLoadMixin, EvolutionaryAlgorithm)}
    classes.update({name: getattr(sb3_xddpg, name) for name in ("GA", "AETD3", "XTD3", "AEDDPG", "XDDPG")})
    names = lambda text: re.findall(r"`(\w+)`", text)  # noqa: E731
    bases = {row[0]: names(row[1]) for row in re.findall(r"^\| `(\w+)` \| ((?:`\w+`(?:, )?)+) \|", doc, re.MULTILINE)}
    assert bases == {name: [base.__name__ for base in cls.__bases__] for name, cls in classes.items()}
    mros = {name: names(line) for name, line in re.findall(r"^- `(\w+)`: ((?:`\w+`(?:, )?)+)$", doc, re.MULTILINE)}
    algorithms = ("GA", "AETD3", "XTD3", "AEDDPG", "XDDPG")
    assert set(mros) == set(algorithms)
    for name in algorithms:
        mro = [cls.__name__ for cls in classes[name].__mro__[1:] if cls not in (ABC, object)]
        assert mros[name] == mro, f"docs/architecture.md gives {name} the MRO {mros[name]}, the code {mro}"


def code_names() -> set[str]:
    """:return: Every identifier of sb3_xddpg's, SB3's and Gymnasium's code (not comments or strings)"""
    import io
    import tokenize

    import gymnasium
    import stable_baselines3

    names = set()
    for root in (PACKAGE, Path(stable_baselines3.__file__).parent, Path(gymnasium.__file__).parent):
        for path in root.rglob("*.py"):
            tokens = tokenize.generate_tokens(io.StringIO(path.read_text()).readline)
            names.update(token.string for token in tokens if token.type == tokenize.NAME)
    return names


def test_every_code_name_the_architecture_doc_cites_exists():
    # docs/architecture.md is read as the code: a name in backticks that looks like code (an identifier, a dotted
    # name, a call) must be a name of the code, and a path a file or folder of the repository.
    doc = (PACKAGE.parent / "docs" / "architecture.md").read_text()
    names = code_names()
    missing = []
    for span in re.findall(r"`([^`\n]+)`", doc):
        if (PACKAGE / span).exists() or (PACKAGE.parent / span).exists() or span.endswith(".pth"):
            continue  # a file or folder of the package or the repository (or of SB3's zip)
        if re.fullmatch(r"[\w./]+", span) and ("/" in span or span.endswith(".py")):
            missing.append(span)
            continue
        call = re.fullmatch(r"([A-Za-z_]\w*(?:\.[A-Za-z_]\w*)*)(?:\(.*\))?", span)
        if call:
            missing += [f"{part} (in `{span}`)" for part in call.group(1).split(".") if part not in names]
    assert not missing, f"docs/architecture.md cites names the code does not have: {missing}"


def test_the_name_check_fails_on_a_made_up_name():
    names = code_names()
    assert "finish_generation" in names and "_count_steps" in names and "_train_on_generation_made_up" not in names


def test_mutation_sigma_has_one_default_that_the_zoo_configs_repeat():
    import inspect

    import yaml

    from sb3_xddpg import GA, XDDPG, XTD3
    from sb3_xddpg.common.checks import MUTATION_SIGMA

    for cls in (GA, XTD3, XDDPG):
        assert inspect.signature(cls.__init__).parameters["mutation_sigma"].default == MUTATION_SIGMA, cls.__name__
    for name in ("ga", "xtd3", "xddpg"):
        config = yaml.safe_load((PACKAGE.parent / "zoo_configs" / f"{name}.yml").read_text())
        values = {env_id: entry["mutation_sigma"] for env_id, entry in config.items() if "mutation_sigma" in entry}
        assert values and set(values.values()) == {MUTATION_SIGMA}, f"zoo_configs/{name}.yml: {values}"


def docstring_lines(source: str) -> int:
    """:return: The lines of every module, class and function docstring of ``source``"""
    lines = 0
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef) and node.body:
            first = node.body[0]
            if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant) and isinstance(first.value.value, str):
                lines += first.end_lineno - first.lineno + 1
    return lines


def test_docstrings_are_at_most_22_percent_of_the_package_and_a_third_of_any_file():
    # SB3's form: a summary line and the :params; the reasoning is told once, in docs/guide (issue 50).
    assert docstring_lines('"""One."""\n\n\ndef f():\n    """\n    Two.\n    """\n') == 4
    total = documented = 0
    over = []
    for path in sorted(PACKAGE.rglob("*.py")):
        source = path.read_text()
        n_lines, n_doc = len(source.splitlines()), docstring_lines(source)
        total, documented = total + n_lines, documented + n_doc
        if n_lines and n_doc / n_lines > 1 / 3:
            over.append(f"{path.relative_to(PACKAGE.parent)} {n_doc / n_lines:.3f}")
    assert not over, f"files whose docstrings are over a third of their lines: {over}"
    share = documented / total
    assert share <= 0.22, f"docstrings are {share:.3f} of the package's lines ({documented} of {total})"


def long_parts(source: str, max_lines: int = 450, max_function_lines: int = 60) -> list[str]:
    """:return: ``file`` if ``source`` is over ``max_lines``, and each function over ``max_function_lines`` but ``__init__``"""
    found = ["file"] if len(source.splitlines()) > max_lines else []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef) and node.name != "__init__":
            if node.end_lineno is not None and node.end_lineno - node.lineno + 1 > max_function_lines:
                found.append(node.name)
    return found


def test_files_are_at_most_450_lines_and_functions_but_constructors_at_most_60():
    # A change stays cheap where a file is read whole and a function at a glance (issue 50).
    assert long_parts("def f():\n" + "    x = 1\n" * 60) == ["f"] and long_parts("x = 1\n" * 451) == ["file"]
    assert long_parts("class A:\n    def __init__(self):\n" + "        x = 1\n" * 70) == []
    over = {str(path.relative_to(PACKAGE.parent)): long_parts(path.read_text()) for path in sorted(PACKAGE.rglob("*.py"))}
    assert not {path: parts for path, parts in over.items() if parts}
