"""The import graph keeps to docs/architecture.md: layers, no cycles, no imports inside functions, no private names."""

import ast
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "spider_mjx"


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def layers() -> tuple[dict, dict]:
    """(module -> layer, layer -> layers it may import) from the table of docs/architecture.md."""
    text = (ROOT / "docs" / "architecture.md").read_text()
    of, allowed = {}, {}
    for line in text.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) != 3 or cells[0] in ("layer", "---") or not cells[1].startswith("`"):
            continue
        layer, modules, may = cells
        for name in re.findall(r"`([\w.]+)`", modules):
            of[f"spider_mjx.{name}"] = layer
        allowed[layer] = {m.strip() for m in may.split(",")}
    return of, allowed


def experiments_may_import() -> set[str]:
    """The layers the scripts of experiments/ may import (their row of docs/architecture.md's table)."""
    text = (ROOT / "docs" / "architecture.md").read_text()
    row = next(line for line in text.splitlines() if line.startswith("| experiments |"))
    return {m.strip() for m in row.strip().strip("|").split("|")[2].split(",")}


def with_packages(target: str) -> list[str]:
    """A module and the packages above it (their ``__init__`` runs when it is imported), the root package aside:
    importing ``spider_mjx.models.contract`` also imports ``spider_mjx.models``."""
    parts = target.split(".")
    return [".".join(parts[:i]) for i in range(2, len(parts) + 1)]


IMPORTED_WHERE_USED = {"spider_mjx.models.rigid.warp_rollout"}
"""Package modules whose import needs an optional extra (NVIDIA Warp), imported where they are first used."""


def package_imports(path: Path) -> list[tuple[str, bool, int]]:
    """(imported package module, inside a function?, line) of every import of the package in a file."""
    tree = ast.parse(path.read_text())
    found = []

    def visit(node, in_function):
        for child in ast.iter_child_nodes(node):
            inner = in_function or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
            if isinstance(child, ast.Import):
                found.extend((a.name, in_function, child.lineno) for a in child.names if a.name.startswith("spider_mjx"))
            elif isinstance(child, ast.ImportFrom) and child.module and child.module.startswith("spider_mjx"):
                for alias in child.names:
                    sub = f"{child.module}.{alias.name}"
                    found.append((sub if sub in MODULES else child.module, in_function, child.lineno))
            visit(child, inner)

    visit(tree, False)
    return found


def test_every_module_has_a_layer():
    of, _ = layers()
    missing = sorted(set(MODULES) - set(of) - {"spider_mjx"})
    assert not missing, f"modules without a layer in docs/architecture.md: {missing}"
    assert not sorted(set(of) - set(MODULES)), "docs/architecture.md names modules that do not exist"


def test_imports_keep_to_the_layers_and_none_sits_in_a_function():
    of, allowed = layers()
    problems = []
    for name, path in MODULES.items():
        for target, in_function, line in package_imports(path):
            where = f"{path.relative_to(ROOT)}:{line} imports {target}"
            if in_function and target not in IMPORTED_WHERE_USED:
                problems.append(f"{where} inside a function")
            if name == "spider_mjx":
                continue
            for imported in with_packages(target):
                if of[imported] not in allowed[of[name]]:
                    problems.append(f"{where}: {of[name]} may not import {of[imported]} ({imported})")
    assert not problems, "\n".join(problems)


MOST_LINES = 400
"""The most lines of one module: a longer one holds more than one concept."""
MOST_CLI_LINES = 300
"""The most lines of one module of the command line, a thin layer over the library."""


def test_no_module_is_long():
    lines = {name: len(path.read_text().splitlines()) for name, path in MODULES.items()}
    long = {name: n for name, n in lines.items()
            if n > (MOST_CLI_LINES if name.startswith("spider_mjx.cli") else MOST_LINES)}
    assert not long, f"modules over {MOST_LINES} lines (the command line's over {MOST_CLI_LINES}): {long}"


MOST_FUNCTION_LINES = 60
"""The most lines of one function of the package: a longer one does more than one thing."""
MOST_RUN_LINES = 120
"""The most lines of ``experiment.Run``'s class body: the run's lifecycle, its host loop and results elsewhere."""


def long_functions(path: Path) -> dict[str, int]:
    """Every function of ``path`` longer than ``MOST_FUNCTION_LINES`` (decorators left out), by name and length."""
    tree = ast.parse(path.read_text())
    return {f"{shown(path)}:{node.name}": node.end_lineno - node.lineno + 1 for node in ast.walk(tree)
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef))
            and node.end_lineno - node.lineno + 1 > MOST_FUNCTION_LINES}


def test_no_function_is_long_and_the_run_class_is_short():
    long = {k: v for path in MODULES.values() for k, v in long_functions(path).items()}
    assert not long, f"functions over {MOST_FUNCTION_LINES} lines: {long}"
    tree = ast.parse(MODULES["spider_mjx.experiment"].read_text())
    run = next(node for node in tree.body if isinstance(node, ast.ClassDef) and node.name == "Run")
    assert run.end_lineno - run.lineno + 1 <= MOST_RUN_LINES


def test_a_long_function_is_found(tmp_path):
    sample = tmp_path / "sample.py"
    sample.write_text("def short():\n    pass\n\n\ndef long():\n" + "    x = 1\n" * MOST_FUNCTION_LINES)
    assert list(long_functions(sample).values()) == [MOST_FUNCTION_LINES + 1]


def test_a_package_import_counts_its_init():
    assert with_packages("spider_mjx.models.contract") == ["spider_mjx.models", "spider_mjx.models.contract"]
    assert with_packages("spider_mjx") == []


def test_experiment_scripts_import_only_the_library_layers():
    of, _ = layers()
    may = experiments_may_import()
    problems = []
    for path in sorted((ROOT / "experiments").glob("*.py")):
        for target, _, line in package_imports(path):
            for imported in with_packages(target):
                if of[imported] not in may:
                    problems.append(f"{shown(path)}:{line} imports {imported} ({of[imported]})")
    assert not problems, "\n".join(problems)


def test_the_import_graph_has_no_cycle():
    graph = {name: {t for t, _, _ in package_imports(path) if t != name} for name, path in MODULES.items()}
    # A package's __init__ is imported with each of its modules; that edge is not a dependency.
    graph = {name: {t for t in targets if not name.startswith(t + ".")} for name, targets in graph.items()}
    state = {}

    def visit(node, trail):
        if state.get(node) == "done":
            return
        assert state.get(node) != "open", f"import cycle: {' -> '.join(trail + [node])}"
        state[node] = "open"
        for target in graph.get(node, ()):
            visit(target, trail + [node])
        state[node] = "done"

    for name in graph:
        visit(name, [])


def shown(path: Path) -> str:
    return str(path.relative_to(ROOT)) if path.is_relative_to(ROOT) else path.name


def private_uses(path: Path):
    """Names with a leading underscore that a file takes from a module of the package other than itself."""
    tree = ast.parse(path.read_text())
    aliases = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name.startswith("spider_mjx"):
                    aliases[a.asname or a.name.split(".")[0]] = a.name
        elif isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("spider_mjx"):
            for a in node.names:
                if a.name.startswith("_"):
                    yield f"{shown(path)}:{node.lineno} imports {node.module}.{a.name}"
                elif f"{node.module}.{a.name}" in MODULES:
                    aliases[a.asname or a.name] = f"{node.module}.{a.name}"
    for node in ast.walk(tree):
        if (isinstance(node, ast.Attribute) and node.attr.startswith("_") and not node.attr.startswith("__")
                and isinstance(node.value, ast.Name) and node.value.id in aliases):
            yield f"{shown(path)}:{node.lineno} uses {aliases[node.value.id]}.{node.attr}"


def test_nothing_outside_a_module_uses_its_underscore_names():
    files = [*PACKAGE.rglob("*.py"), *(ROOT / "tests").glob("*.py"), *(ROOT / "experiments").glob("*.py"),
             *(ROOT / "notebooks").glob("*.py")]
    problems = [p for f in files for p in private_uses(f)]
    assert not problems, "\n".join(problems)


def test_private_use_is_found(tmp_path):
    # The check itself: a file that reaches into a model's private names is reported, once per use.
    sample = tmp_path / "sample.py"
    sample.write_text("from spider_mjx.models import rigid\nrigid._Layout\nfrom spider_mjx.anneal import _propose\n")
    assert len(list(private_uses(sample))) == 2


def fresh_python(code: str) -> str:
    """What ``code`` prints in a new interpreter on the CPU (it must exit 0)."""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                         env={"JAX_PLATFORMS": "cpu", "PATH": ""})
    assert out.returncode == 0, out.stderr
    return out.stdout.strip()


def test_importing_the_command_line_starts_no_jax_backend_and_loads_no_mjx():
    # A multi-process run must call jax.distributed.initialize before JAX's backend starts; MJX takes seconds to
    # import, which --help, a bad flag's sentence and a MuJoCo C run need not wait for.
    code = "import sys, jax._src.xla_bridge as xb, spider_mjx.cli; print(bool(xb._backends), 'mujoco.mjx' in sys.modules)"
    assert fresh_python(code) == "False False"


def test_the_annealer_imports_without_mujoco():
    # The annealer's kernels know legs, not models: importing it loads neither spider nor MuJoCo.
    code = "import sys, spider_mjx.anneal; print('mujoco' in sys.modules, 'spider_mjx.models' in sys.modules)"
    assert fresh_python(code) == "False False"


def test_the_point_mass_spider_loads_without_mujoco():
    # The registry imports a model's package when it is first asked for: a point-mass user never loads MuJoCo.
    code = "import sys, spider_mjx.models as m; m.load('pointmass'); print('mujoco' in sys.modules)"
    assert fresh_python(code) == "False"
    code = "import sys, spider_mjx.models as m; m.load('rigid', backend='mujoco'); print('mujoco' in sys.modules)"
    assert fresh_python(code) == "True"


@pytest.mark.parametrize("module", ["spider_mjx.anneal", "spider_mjx.models", "spider_mjx.experiment"])
def test_the_library_imports_without_the_cli_library(module):
    assert fresh_python(f"import sys, {module}; print('tyro' in sys.modules)") == "False"


def name_branches(path: Path, names: set[str], subject: str = r"model|backend"):
    """Comparisons of a model or simulator (``backend``; or what ``subject`` matches) with one of ``names``:
    ``model.name == "rigid"``, ``backend != "mjx"``, ``args.model in ("pointmass", "rigid")``."""
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if not isinstance(node, ast.Compare):
            continue
        operands = [node.left, *node.comparators]
        named = [o for o in operands if isinstance(o, ast.Constant) and o.value in names
                 or isinstance(o, (ast.Tuple, ast.List, ast.Set)) and any(
                     isinstance(e, ast.Constant) and e.value in names for e in o.elts)]
        asked = [o for o in operands if o not in named and re.search(subject, ast.unparse(o))]
        if named and asked:
            yield f"{shown(path)}:{node.lineno}: {ast.unparse(node)}"


def test_no_model_or_simulator_name_is_branched_on_outside_the_models():
    # Who can do what is the model's to say (models.capabilities, the model's methods), not a test of its name.
    from spider_mjx import models
    from spider_mjx.models import rigid

    names = set(models.NAMES) | set(models.RENAMED) | set(rigid.BACKENDS)
    sources = [p for p in PACKAGE.rglob("*.py") if "models" not in p.relative_to(PACKAGE).parts]
    sources += [*(ROOT / "experiments").glob("*.py"), *(ROOT / "notebooks").glob("*.py")]
    problems = [p for f in sorted(sources) for p in name_branches(f, names)]
    assert not problems, "\n".join(problems)


OPTIMIZER_MODULES = ("anneal.py", "annealing.py", "evolution.py", "gradient.py", "optimizers.py")


def test_no_optimizer_name_is_branched_on_outside_the_optimizers_and_their_registry():
    # What an optimizer needs and reports is its module's to say (search's contract), not a test of its name.
    from spider_mjx import optimizers

    names = set(optimizers.NAMES)
    sources = [p for p in PACKAGE.rglob("*.py") if p.name not in OPTIMIZER_MODULES]
    sources += [*(ROOT / "experiments").glob("*.py"), *(ROOT / "notebooks").glob("*.py")]
    problems = [p for f in sorted(sources) for p in name_branches(f, names, r"optimizer|algorithm|method")]
    assert not problems, "\n".join(problems)


def test_a_name_branch_is_found(tmp_path):
    sample = tmp_path / "sample.py"
    sample.write_text('if model.name == "rigid": pass\nif backend != "mjx": pass\nif args.model in ("pointmass",): pass\n'
                      'if "rigid" in groups: pass\nif backend != "auto": pass\n')
    assert len(list(name_branches(sample, {"rigid", "pointmass", "mjx"}))) == 3
    sample.write_text('if population.optimizer == "sa": pass\nif config.algorithm != "openes": pass\n')
    assert len(list(name_branches(sample, {"sa", "openes"}, r"optimizer|algorithm|method"))) == 2


SHARED_NAMES = {
    "seed": "a run's seed and a rough terrain's are different settings",
    "posture": "a model's capability (Capabilities) and the rigid spider's setting that uses it",
    "overwrite": "a flag of several commands, each command's own",
    "smoke": "a flag of several commands, each command's own",
    "femur_m": "each spider's own segment: the point-mass and the rigid robot's femurs happen to be as long",
    "tibia_m": "each spider's own segment: the point-mass and the rigid robot's tibiae happen to be as long",
}
"""Field names that several classes give the same default without it being one setting written twice."""


def literal_defaults(paths) -> dict[tuple[str, str], list[str]]:
    """(field name, default as written) -> where, for every class field whose default is a literal (not None)."""
    found = {}
    for path in paths:
        for cls in ast.walk(ast.parse(path.read_text())):
            if not isinstance(cls, ast.ClassDef):
                continue
            for node in cls.body:
                if (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)
                        and isinstance(node.value, ast.Constant) and node.value.value is not None):
                    key = (node.target.id, repr(node.value.value))
                    found.setdefault(key, []).append(f"{shown(path)}:{node.lineno} {cls.name}")
    return found


def test_no_setting_default_is_written_twice():
    # A default lives with its owner; a flag, a TOML reader or another config refers to it (``RunOptions.rerun``).
    twice = {key: where for key, where in literal_defaults(sorted(PACKAGE.rglob("*.py"))).items()
             if len(where) > 1 and key[0] not in SHARED_NAMES}
    assert not twice, "\n".join(f"{name} = {value}: {', '.join(where)}" for (name, value), where in twice.items())


def test_a_default_written_twice_is_found(tmp_path):
    sample = tmp_path / "sample.py"
    sample.write_text("class A:\n    validate_s: float = 20.0\nclass B:\n    validate_s: float = 20.0\n"
                      "    rerun: str = A.rerun\n    top: int | None = None\n")
    assert list(literal_defaults([sample])) == [("validate_s", "20.0")]
    assert len(literal_defaults([sample])[("validate_s", "20.0")]) == 2


def flag_strings(path: Path):
    """String literals other than docstrings that name a command-line flag or command (``--out``,
    ``spider-mjx anneal``): the library's sentences name settings by their field names."""
    tree = ast.parse(path.read_text())
    docstrings = {id(node.value) for node in ast.walk(tree) if isinstance(node, ast.Expr)}
    for node in ast.walk(tree):
        if (isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docstrings
                and re.search(r"(?<![\w-])--[a-z]|spider-mjx (anneal|sweep|study|repertoire|replay|bench)", node.value)):
            yield f"{shown(path)}:{node.lineno}: {node.value[:80]!r}"


def test_the_library_speaks_in_field_names_and_only_the_cli_in_flags():
    sources = [p for p in sorted(PACKAGE.rglob("*.py")) if p.relative_to(PACKAGE).parts[0] != "cli"]
    problems = [p for f in sources for p in flag_strings(f)]
    assert not problems, "\n".join(problems)


def test_a_flag_in_a_library_sentence_is_found(tmp_path):
    sample = tmp_path / "sample.py"
    sample.write_text('"""Run with --out DIR."""\nraise ValueError(f"--chains {n} must be positive")\n'
                      'raise ValueError("`chains` must be positive")\nhint = "see `spider-mjx anneal --help`"\n')
    assert len(list(flag_strings(sample))) == 2
