"""Every public name of the package has a docstring, and every public function and method a
return annotation (the brief's "docs for every public name", "type hints on public APIs")."""

from __future__ import annotations

import importlib
import inspect
import pkgutil

import gamfq_trl


def public_objects():
    """``(qualified name, object, is_callable_to_annotate)`` for each public module, class,
    function and method defined in the package (not re-exports)."""
    for info in pkgutil.walk_packages(gamfq_trl.__path__, "gamfq_trl."):
        mod = importlib.import_module(info.name)
        yield info.name, mod, False
        for name, obj in vars(mod).items():
            if name.startswith("_") or getattr(obj, "__module__", None) != mod.__name__:
                continue
            if inspect.isfunction(obj):
                yield f"{info.name}.{name}", obj, True
            elif inspect.isclass(obj):
                yield f"{info.name}.{name}", obj, False
                for attr, member in vars(obj).items():
                    if attr.startswith("_"):
                        continue
                    if isinstance(member, property):
                        yield f"{info.name}.{name}.{attr}", member.fget, False
                        continue
                    func = getattr(member, "__func__", member)  # static / class methods
                    if inspect.isfunction(func):
                        yield f"{info.name}.{name}.{attr}", func, True


def test_public_names_have_docstrings() -> None:
    missing = [name for name, obj, _ in public_objects() if not (obj.__doc__ or "").strip()]
    assert not missing, f"public names without a docstring: {missing}"


def test_public_functions_have_return_annotations() -> None:
    missing = [
        name
        for name, obj, annotate in public_objects()
        if annotate and "return" not in obj.__annotations__
    ]
    assert not missing, f"public functions without a return annotation: {missing}"
