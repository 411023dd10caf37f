"""The type stub of the Rust extension (python/ctkrs/_core.pyi) matches the built module.

Two independent checks: a fast one that compares the stub's syntax tree with
``inspect.signature`` of the extension's functions (PyO3 sets
``__text_signature__``), and ``mypy.stubtest``. The fast check is shown to
fail on a drifted stub, so it cannot pass vacuously. Also: ``py.typed`` is
there, and every public name of the stub and of the front-door modules has a
docstring.
"""

from __future__ import annotations

import ast
import inspect
import os
import subprocess
import sys
from pathlib import Path

import pytest

import ctkrs
from ctkrs import _core, analysis, cli, plotting

PKG = Path(ctkrs.__file__).resolve().parent
STUB = PKG / "_core.pyi"


def _stub_tree(source: str | None = None) -> ast.Module:
    return ast.parse(STUB.read_text(encoding="utf-8") if source is None else source)


def _params(a: ast.arguments, drop_first: bool = False) -> list[tuple[str, str, object]]:
    pos = a.posonlyargs + a.args
    defaults: list[object] = [inspect.Parameter.empty] * (len(pos) - len(a.defaults)) + [
        ast.literal_eval(d) for d in a.defaults
    ]
    params = [(p.arg, "POSITIONAL_ONLY" if p in a.posonlyargs else "POSITIONAL_OR_KEYWORD", d)
              for p, d in zip(pos, defaults)]
    if a.vararg:
        params.append((a.vararg.arg, "VAR_POSITIONAL", inspect.Parameter.empty))
    for p, d in zip(a.kwonlyargs, a.kw_defaults):
        params.append((p.arg, "KEYWORD_ONLY", inspect.Parameter.empty if d is None else ast.literal_eval(d)))
    if a.kwarg:
        params.append((a.kwarg.arg, "VAR_KEYWORD", inspect.Parameter.empty))
    return params[1:] if drop_first else params


def _stub_api(tree: ast.Module):
    """Functions as [(name, kind, default)], constants as {name: annotation}, classes as
    {name: {member: params, or "property"}} (``__new__``'s params are the constructor's), and __all__."""
    funcs: dict[str, list[tuple[str, str, object]]] = {}
    consts: dict[str, str] = {}
    classes: dict[str, dict[str, object]] = {}
    all_: list[str] | None = None
    for node in tree.body:
        if isinstance(node, ast.FunctionDef):
            funcs[node.name] = _params(node.args)
        elif isinstance(node, ast.ClassDef):
            members: dict[str, object] = {}
            for m in node.body:
                if isinstance(m, ast.FunctionDef):
                    names = {d.id for d in m.decorator_list if isinstance(d, ast.Name)}
                    members[m.name] = "property" if "property" in names else _params(
                        m.args, drop_first="staticmethod" not in names)
            classes[node.name] = members
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            name = node.target.id
            if not name.startswith("_") or name.startswith("__"):
                consts[name] = ast.unparse(node.annotation)
        elif isinstance(node, ast.Assign) and any(isinstance(t, ast.Name) and t.id == "__all__" for t in node.targets):
            all_ = list(ast.literal_eval(node.value))
    return funcs, consts, classes, all_


def _signature(obj) -> list[tuple[str, str, object]]:
    return [(p.name, p.kind.name, p.default) for p in inspect.signature(obj).parameters.values()]


def _runtime_api():
    funcs, consts, classes = {}, {}, {}
    for name in dir(_core):
        obj = getattr(_core, name)
        if name.startswith("__") and name != "__version__":
            continue
        if isinstance(obj, type):
            members: dict[str, object] = {}
            for m, attr in vars(obj).items():
                if m.startswith("_"):
                    continue
                members[m] = "property" if inspect.isdatadescriptor(attr) else [
                    p for p in _signature(getattr(obj, m)) if p[0] != "self"
                ]
            if "__new__" in vars(obj) and getattr(obj, "__text_signature__", None):
                members["__new__"] = _signature(obj)
            classes[name] = members
        elif callable(obj):
            funcs[name] = _signature(obj)
        else:
            consts[name] = type(obj)
    return funcs, consts, classes


def stub_drift(source: str | None = None) -> list[str]:
    """Differences between the stub (or ``source``) and the built extension; [] when in step."""
    s_funcs, s_consts, s_classes, s_all = _stub_api(_stub_tree(source))
    r_funcs, r_consts, r_classes = _runtime_api()
    problems = []
    for name in sorted(set(r_funcs) - set(s_funcs)):
        problems.append(f"function {name} is in the module but not in the stub")
    for name in sorted(set(s_funcs) - set(r_funcs)):
        problems.append(f"function {name} is in the stub but not in the module")
    for name in sorted(set(s_funcs) & set(r_funcs)):
        if s_funcs[name] != r_funcs[name]:
            problems.append(f"{name}: stub {s_funcs[name]} != module {r_funcs[name]}")
    for name in sorted(set(r_classes) ^ set(s_classes)):
        problems.append(f"class {name} is in only one of stub and module")
    for name in sorted(set(r_classes) & set(s_classes)):
        if s_classes[name] != r_classes[name]:
            problems.append(f"class {name}: stub {s_classes[name]} != module {r_classes[name]}")
    for name in sorted(set(r_consts) ^ set(s_consts)):
        problems.append(f"constant {name} is in only one of stub and module")
    for name in sorted(set(r_consts) & set(s_consts)):
        ann = s_consts[name]
        inner = ann[len("Final["):-1] if ann.startswith("Final[") else ann
        if inner != r_consts[name].__name__:
            problems.append(f"constant {name}: stub {ann}, module {r_consts[name].__name__}")
    if s_all != list(getattr(_core, "__all__", [])):
        problems.append(f"__all__: stub {s_all} != module {getattr(_core, '__all__', None)}")
    return problems


def test_stub_matches_the_extension():
    assert stub_drift() == []


@pytest.mark.parametrize(
    "old, new",
    [
        ("    def predict(self, at: _F64, input: _InputSpec)", "    def predict(self, t: _F64, input: _InputSpec)"),
        ("    max_iter: int | None = None,\n", "    max_iter: int | None = 5,\n"),
        ("    max_iter: int | None = None,\n", ""),
        ("DENSE_MAX_SAMPLES: Final[int]", "DENSE_MAX_SAMPLES: Final[float]"),
        ("    def dc_gain(self)", "    def dc_gain_at_zero(self)"),
        ("    @property\n    def best(self) -> OrderFit: ...\n", ""),
        ("@final\nclass AtBound:", "@final\nclass AtBounds:"),
    ],
)
def test_the_check_catches_drift(old, new):
    source = STUB.read_text(encoding="utf-8")
    assert old in source
    assert stub_drift(source.replace(old, new, 1)) != []


def test_mypy_stubtest(tmp_path):
    """mypy's own stub checker on ctkrs._core (the rest of the package is not its subject)."""
    pytest.importorskip("mypy")
    cfg = tmp_path / "mypy.ini"
    cfg.write_text(
        "[mypy]\nignore_missing_imports = True\nfollow_imports = silent\ncache_dir = {}\n"
        "[mypy-ctkrs.*]\nignore_errors = True\n[mypy-ctkrs._core]\nignore_errors = False\n".format(tmp_path / "cache")
    )
    env = dict(os.environ)
    parent = str(PKG.parent)
    env["MYPYPATH"] = parent
    env["PYTHONPATH"] = os.pathsep.join([parent, env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    p = subprocess.run([sys.executable, "-m", "mypy.stubtest", "--mypy-config-file", str(cfg), "ctkrs._core"],
                       capture_output=True, text=True, cwd=tmp_path, env=env, timeout=900)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "Success: no issues found in 1 module" in p.stdout


def test_py_typed_marker():
    assert (PKG / "py.typed").is_file()


def test_stub_docstrings():
    """Every public name of the stub is documented (the constants by the string after them)."""
    tree = _stub_tree()
    body = tree.body
    assert ast.get_docstring(tree)
    for i, node in enumerate(body):
        if isinstance(node, ast.FunctionDef):
            assert ast.get_docstring(node), node.name
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name) and not node.target.id.startswith("_F"):
            if node.target.id.startswith("_") and not node.target.id.startswith("__"):
                continue
            nxt = body[i + 1] if i + 1 < len(body) else None
            assert isinstance(nxt, ast.Expr) and isinstance(nxt.value, ast.Constant) and isinstance(nxt.value.value, str), \
                node.target.id


@pytest.mark.parametrize("module", [cli, plotting, analysis])
def test_front_door_docstrings(module):
    assert module.__doc__
    for name in module.__all__:
        obj = getattr(module, name)
        if callable(obj):
            assert inspect.getdoc(obj), f"{module.__name__}.{name}"
