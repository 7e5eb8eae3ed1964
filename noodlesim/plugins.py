"""Code that a user names by a path: ``"module:attribute"`` or ``"path/to/file.py:attribute"``.

The estimator loader (:func:`noodlesim.estimator.load_weight_estimator`) and a benchmark's own
policy (``noodlesim bench --policy custom --policy-factory SPEC``) are named so. The attribute may be
dotted (``"learn.runs:WeightModel.from_run"``). A module is imported from the Python path; a file
(relative paths from the working directory) is loaded as a module of its own, under a name made from
its absolute path and its content (``noodlesim_user_<hash>``), so that two files of the same name do
not collide and a file edited since it was loaded is loaded again (a module edited since this module
first resolved it is reloaded). A file's own imports see the Python path, not its folder.

:func:`source_sha256` fingerprints the file that defines the object, so a run can refuse to go on
under another version of it. Every error is a ``ValueError`` whose message starts with the name of
the field that held the path (``"loader: ..."``, ``"policy_factory: ..."``).
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import sys
from pathlib import Path
from types import ModuleType
from typing import Any

USER_MODULE_PREFIX = "noodlesim_user_"
_MODULE_SHA: dict[str, str] = {}  # module -> sha256 of its source when resolve() last saw it


def parse(spec: Any, field: str) -> tuple[str, str]:
    """(module or file, attribute) of ``spec``; a ValueError naming ``field`` when it is neither form."""
    source, sep, attribute = spec.rpartition(":") if isinstance(spec, str) else ("", "", "")
    if not sep or not source or not attribute:
        raise ValueError(f"{field}: must be 'module:attribute' or 'file.py:attribute', got {spec!r}")
    return source, attribute


def is_file_source(source: str) -> bool:
    """Whether a spec's source part names a file (ends in ``.py``) rather than a module."""
    return source.endswith(".py")


def source_file(spec: str, field: str) -> Path:
    """The file that defines ``spec``'s module: the named file, or the module's source found on the
    Python path (its parent packages are imported, the module itself is not)."""
    source, _ = parse(spec, field)
    if is_file_source(source):
        path = Path(source).expanduser()
        if not path.is_file():
            raise ValueError(f"{field}: {spec!r}: no file {source}")
        return path.resolve()
    try:
        found = importlib.util.find_spec(source)
    except (ImportError, ValueError) as e:
        raise ValueError(f"{field}: {spec!r}: cannot import {source!r} ({e})") from None
    if found is None:
        raise ValueError(f"{field}: {spec!r}: no module {source!r} on the Python path")
    if not found.origin or not Path(found.origin).is_file():
        raise ValueError(f"{field}: {spec!r}: module {source!r} has no source file")
    return Path(found.origin)


def source_sha256(spec: str, field: str) -> str:
    """sha256 (hex) of :func:`source_file`'s bytes."""
    return hashlib.sha256(source_file(spec, field).read_bytes()).hexdigest()


def _load_file(path: Path, spec: str, field: str) -> ModuleType:
    # named by the path and the content: a file edited since it was loaded in this process loads anew
    content = hashlib.sha256(path.read_bytes()).hexdigest()
    name = USER_MODULE_PREFIX + hashlib.sha256(f"{path}\0{content}".encode()).hexdigest()[:16]
    loaded = sys.modules.get(name)
    if loaded is not None:
        return loaded
    module_spec = importlib.util.spec_from_file_location(name, path)
    if module_spec is None or module_spec.loader is None:
        raise ValueError(f"{field}: {spec!r}: {path} cannot be loaded as a Python module")
    module = importlib.util.module_from_spec(module_spec)
    sys.modules[name] = module  # before it runs: dataclasses and pickling look their module up there
    try:
        module_spec.loader.exec_module(module)
    except Exception:
        del sys.modules[name]
        raise
    return module


def resolve(spec: str, field: str, *, must_be_callable: bool = True) -> Any:
    """The object ``spec`` names, its module imported (or its file loaded) now. An import that fails
    inside the user's module raises as it is, with its own traceback."""
    source, attribute = parse(spec, field)
    if is_file_source(source):
        obj: Any = _load_file(source_file(spec, field), spec, field)
    else:
        try:
            obj = importlib.import_module(source)
        except ModuleNotFoundError as e:
            if e.name is None or not (source == e.name or source.startswith(e.name + ".")):
                raise  # the module exists and one of its own imports failed
            raise ValueError(f"{field}: {spec!r}: no module {source!r} on the Python path") from None
        origin = getattr(obj, "__file__", None)
        if origin and Path(origin).is_file():
            now = hashlib.sha256(Path(origin).read_bytes()).hexdigest()
            if _MODULE_SHA.setdefault(source, now) != now:  # edited since it was first resolved here
                obj = importlib.reload(obj)
                _MODULE_SHA[source] = now
    for part in attribute.split("."):
        try:
            obj = getattr(obj, part)
        except AttributeError as e:
            raise ValueError(f"{field}: {spec!r}: no attribute {part!r} there") from e
    if must_be_callable and not callable(obj):
        raise ValueError(f"{field}: {spec!r} is not callable")
    return obj
