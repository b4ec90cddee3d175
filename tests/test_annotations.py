"""Every public function, method and constructor of the package is fully annotated: each
parameter (self and cls of a method aside, *args and **kwargs included) and the return type
(`__init__` needs its parameters only). Names starting with `_` other than `__init__` are
private and exempt, and so is everything inside a private class or inside a function."""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent.parent / "mimictouch_drake"


def _missing(body: list[ast.stmt], where: str, prefix: str = "",
             in_class: bool = False) -> list[str]:
    found = []
    for node in body:
        if isinstance(node, ast.ClassDef) and not node.name.startswith("_"):
            found += _missing(node.body, where, prefix + node.name + ".", True)
        elif isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            if node.name.startswith("_") and node.name != "__init__":
                continue
            args = node.args.posonlyargs + node.args.args + node.args.kwonlyargs
            if in_class and args and args[0].arg in ("self", "cls"):
                args = args[1:]
            bad = [a.arg for a in args if a.annotation is None]
            if node.args.vararg and node.args.vararg.annotation is None:
                bad.append("*" + node.args.vararg.arg)
            if node.args.kwarg and node.args.kwarg.annotation is None:
                bad.append("**" + node.args.kwarg.arg)
            if node.returns is None and node.name != "__init__":
                bad.append("return")
            if bad:
                found.append(f"{where}:{node.lineno} {prefix}{node.name}: {', '.join(bad)}")
    return found


def missing_annotations(source: str, where: str = "<source>") -> list[str]:
    """`file:line name: what is missing` for each public function, method or constructor of
    `source` that lacks an annotation."""
    return _missing(ast.parse(source, filename=where).body, where)


def test_every_public_function_is_annotated():
    missing = []
    for path in sorted(PACKAGE.rglob("*.py")):
        missing += missing_annotations(path.read_text(),
                                       str(path.relative_to(PACKAGE.parent)))
    assert not missing, (f"{len(missing)} public functions lack annotations:\n"
                         + "\n".join(missing))


def test_the_walker_finds_a_missing_parameter_and_a_missing_return():
    source = '''
def good(x: int, *args: str, y: float = 1.0, **kwargs: bool) -> int:
    def inner(z):  # inside a function: not public API
        return z
    return x

def no_parameter(x, y: int) -> int:
    return y

def no_return(x: int):
    return x

def _private(x):
    return x

class Public:
    def __init__(self, a):
        pass

    def method(self, b: int):
        pass

    @classmethod
    def make(cls, *args, **kwargs) -> "Public":
        return cls(1)

    def _helper(self, c):
        pass

    class Inner:
        def __init__(self, d: int):
            pass

class _Private:
    def method(self, x):
        pass
'''
    assert missing_annotations(source, "m.py") == [
        "m.py:7 no_parameter: x",
        "m.py:10 no_return: return",
        "m.py:17 Public.__init__: a",
        "m.py:20 Public.method: return",
        "m.py:24 Public.make: *args, **kwargs",
    ]
    assert missing_annotations("def f(x: int) -> None:\n    pass\n") == []
