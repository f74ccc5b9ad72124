"""Input checks run before any long work: output paths, typed settings, number ranges.

Every check raises a :class:`~dartmpc.errors.DartError` subclass with one line naming the
input and the problem; nothing here is slow (no file is written, no track is loaded).
"""

from __future__ import annotations

import dataclasses
import math
import os
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from dartmpc.errors import ConfigError

#: Image formats the plots can be written in (matplotlib's savefig formats).
IMAGE_SUFFIXES: tuple[str, ...] = (".png", ".pdf", ".svg", ".svgz", ".jpg", ".jpeg", ".eps",
                                   ".ps", ".tif", ".tiff", ".webp", ".pgf")


def _limits(folder: Path) -> tuple[int, int]:
    """(longest file name, longest path) in bytes the file system of ``folder`` allows."""
    try:
        return os.pathconf(folder, "PC_NAME_MAX"), os.pathconf(folder, "PC_PATH_MAX")
    except (OSError, ValueError, AttributeError):
        return 255, 4096


def _existing_ancestor(p: Path) -> Path:
    q = p.absolute()
    while not q.exists() and q != q.parent:
        q = q.parent
    return q


def _check_names(p: Path, what: str) -> None:
    """Empty paths, NUL bytes, names and paths longer than the file system allows."""
    text = str(p)
    if not text or "\0" in text:
        raise ConfigError(f"{what}: {text!r} is not a valid path")
    name_max, path_max = _limits(Path.cwd())
    for part in p.parts:
        if len(os.fsencode(part)) > name_max:
            raise ConfigError(f"{what}: the name {part[:40]!r}... is longer than {name_max} "
                              "bytes")
    if len(os.fsencode(str(p.absolute()))) >= path_max:
        raise ConfigError(f"{what}: the path is longer than {path_max} bytes")


def _check_path(p: Path, what: str) -> Path:
    """The nearest existing ancestor of ``p`` after checking folders and write access."""
    anc = _existing_ancestor(p)
    if not anc.is_dir():
        raise ConfigError(f"{what} {p}: {anc} is a file, not a folder")
    if not os.access(anc, os.W_OK | os.X_OK):
        raise ConfigError(f"{what} {p}: the folder {anc} is not writable")
    return anc


def check_output_dir(path: str | os.PathLike, what: str = "--out") -> Path:
    """``path`` as a folder that can be created or written (raises ConfigError otherwise)."""
    p = Path(path)
    _check_names(p, what)
    try:
        if p.exists() and not p.is_dir():
            raise ConfigError(f"{what} {p}: exists and is not a folder")
        _check_path(p, what)
    except OSError as exc:
        raise ConfigError(f"{what} {p}: {exc.strerror or type(exc).__name__}") from None
    return p


def check_output_file(path: str | os.PathLike, what: str = "--out",
                      suffixes: tuple[str, ...] | None = None) -> Path:
    """``path`` as a file that can be written; ``suffixes``: the allowed extensions."""
    p = Path(path)
    _check_names(p, what)
    if suffixes is not None and p.suffix.lower() not in suffixes:
        raise ConfigError(f"{what} {p}: unknown file type {p.suffix or '(none)'!r} "
                          f"(use one of {', '.join(suffixes)})")
    try:
        if p.is_dir() or str(path).endswith(("/", os.sep)):
            raise ConfigError(f"{what} {p}: is a folder, expected a file name")
        _check_path(p.parent if p.is_file() else p, what)   # an existing file is rewritten
        if p.exists() and not os.access(p, os.W_OK):
            raise ConfigError(f"{what} {p}: the file is not writable")
    except OSError as exc:
        raise ConfigError(f"{what} {p}: {exc.strerror or type(exc).__name__}") from None
    return p


def check_image_file(path: str | os.PathLike, what: str = "--plot") -> Path:
    """An output image path with a known extension (:data:`IMAGE_SUFFIXES`)."""
    return check_output_file(path, what, IMAGE_SUFFIXES)


def check_number(value: Any, what: str, *, lo: float | None = None, hi: float | None = None,
                 lo_open: bool = False, integer: bool = False) -> float:
    """``value`` as a finite number in [lo, hi] (``lo_open``: (lo, hi]); else ConfigError."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{what} must be a number, got {value!r}")
    if integer and int(value) != value:
        raise ConfigError(f"{what} must be an integer, got {value!r}")
    if not math.isfinite(value):
        raise ConfigError(f"{what} must be finite, got {value!r}")
    if lo is not None and (value <= lo if lo_open else value < lo):
        raise ConfigError(f"{what} must be {'>' if lo_open else '>='} {lo:g}, got {value!r}")
    if hi is not None and value > hi:
        raise ConfigError(f"{what} must be <= {hi:g}, got {value!r}")
    return value


def _type_ok(tp: Any, v: Any) -> bool:
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if tp is Any or tp is object:
        return True
    if origin in (typing.Union, types.UnionType):
        return any(_type_ok(a, v) for a in args)
    if tp is type(None):
        return v is None
    if tp is bool:
        return isinstance(v, bool)
    if tp is int:
        return isinstance(v, int) and not isinstance(v, bool)
    if tp is float:
        return (isinstance(v, (int, float)) and not isinstance(v, bool)
                and math.isfinite(float(v)))
    if tp is str:
        return isinstance(v, str)
    if origin is tuple:
        if not isinstance(v, (list, tuple)):
            return False
        if len(args) == 2 and args[1] is Ellipsis:
            return all(_type_ok(args[0], x) for x in v)
        return len(args) == len(v) and all(_type_ok(a, x) for a, x in zip(args, v))
    if origin in (Mapping, dict) or tp in (dict, Mapping):
        return isinstance(v, Mapping)
    if dataclasses.is_dataclass(tp):
        return isinstance(v, (tp, Mapping))
    return True   # a type these checks do not know: the class's own checks decide


def _type_text(tp: Any) -> str:
    text = getattr(tp, "__name__", None) or str(tp)
    return text.replace("typing.", "").replace("NoneType", "null")


def build_settings(cls: type, values: Mapping[str, Any], where: str) -> Any:
    """``cls(**values)`` for a settings dataclass, with every value checked against the
    field's type first (numbers finite, lists for tuples) and unknown keys refused.

    Raises ConfigError naming ``where``, the key and the expected type.
    """
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    kw: dict[str, Any] = {}
    for key, v in values.items():
        if key not in names:
            raise ConfigError(f"{where}: unknown setting {key!r} (known: {', '.join(sorted(names))})")
        tp = hints.get(key, Any)
        if not _type_ok(tp, v):
            raise ConfigError(f"{where}: setting {key!r} must be {_type_text(tp)}, got {v!r}")
        kw[key] = _tupled(v)
    try:
        return cls(**kw)
    except (TypeError, ValueError, OverflowError) as exc:
        raise ConfigError(f"{where}: {exc}") from None


def _tupled(v: Any) -> Any:
    return tuple(_tupled(x) for x in v) if isinstance(v, list) else v
