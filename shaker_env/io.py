"""File input and output shared by every layer.

Atomic writing (``atomic_*``): a reader never sees a half-written file, an interrupted run loses
nothing. :func:`load_yaml`: YAML the user wrote, read safely (YAML 1.2 numbers, aliases bounded).
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import os
import re
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import yaml


def samples_sha256(values: np.ndarray) -> str:
    """SHA-256 of an array's samples as float64: the same samples on the same machine (a resumed run, a lab
    folder) give the same hash; another CPU's last bits may not, so compare within a tolerance across machines."""
    return hashlib.sha256(np.ascontiguousarray(values, dtype=np.float64).tobytes()).hexdigest()


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` via a temporary file in the same folder and ``os.replace``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        # mkstemp creates 0600 files; results are meant to be shared like any file the user writes.
        umask = os.umask(0)
        os.umask(umask)
        os.fchmod(fd, 0o666 & ~umask)
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write UTF-8 ``text`` atomically."""
    atomic_write_bytes(path, text.encode("utf-8"))


def json_default(o: Any) -> Any:
    """``json.dumps``'s ``default``: numpy scalars and arrays, and paths, as JSON values."""
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


#: the key of the digest a sealed JSON document carries over the rest of its content
SEAL_KEY = "digest"


def _digest(doc: dict[str, Any]) -> str:
    body = {key: value for key, value in doc.items() if key != SEAL_KEY}
    return hashlib.sha256(json.dumps(body, sort_keys=True, default=json_default).encode()).hexdigest()


def seal(doc: dict[str, Any]) -> dict[str, Any]:
    """``doc`` as JSON reads it back, with a digest of its content (:data:`SEAL_KEY`), so that an edit made
    to the written file is found on reading (:func:`seal_broken`): a guard against slips, not against intent."""
    out = json.loads(json.dumps({k: v for k, v in doc.items() if k != SEAL_KEY}, default=json_default))
    out[SEAL_KEY] = _digest(out)
    return out


def seal_broken(doc: dict[str, Any]) -> bool:
    """Whether a document read back was :func:`seal`-ed and edited since (one without a digest is not)."""
    return SEAL_KEY in doc and doc[SEAL_KEY] != _digest(doc)


def atomic_write_json(path: str | Path, obj: Any) -> None:
    """Write ``obj`` as indented JSON atomically (numpy scalars and arrays converted)."""
    atomic_write_text(path, json.dumps(obj, indent=2, default=json_default) + "\n")


def atomic_write_csv(path: str | Path, columns: dict[str, Sequence[float] | np.ndarray], fmt: str = "%.9g") -> None:
    """Write equal-length columns as a CSV with a header row, atomically."""
    names = list(columns)
    data = np.column_stack([np.asarray(columns[n], dtype=float) for n in names])
    buf = io.StringIO()
    np.savetxt(buf, data, delimiter=",", header=",".join(names), comments="", fmt=fmt)
    atomic_write_text(path, buf.getvalue())


def read_csv(path: str | Path) -> dict[str, np.ndarray]:
    """The columns of a CSV written by :func:`atomic_write_csv` (a header row, then numbers), by name.

    Raises ``OSError`` (unreadable) or ``ValueError`` (no header, a cell that is not a number, ragged rows, a
    last line without its line break: cut off).
    """
    with open(path, encoding="utf-8") as fh:
        text = fh.read()
    header, _, body = text.partition("\n")
    names = [c.strip() for c in header.strip().split(",")]
    if not names or not all(names):
        raise ValueError(f"{path}: expected a header row of column names")
    if body.strip() and not text.endswith("\n"):
        # atomic_write_csv ends every row with a line break: without one the file was cut (a copy, a full disk),
        # and a number cut short (2.999000,7) still parses as a number
        raise ValueError(f"{path}: line {text.count(chr(10)) + 1}: the last line has no line break: the file "
                         "was cut off mid-row; write or copy it again")
    data = np.loadtxt(io.StringIO(body), delimiter=",", ndmin=2, dtype=float)
    if data.size and data.shape[1] != len(names):
        raise ValueError(f"{path}: {data.shape[1]} columns, but the header names {len(names)}")
    return {name: (data[:, i].copy() if data.size else np.zeros(0)) for i, name in enumerate(names)}


_PLAIN_NUMBER = re.compile(r"^[-+]?[0-9]+(?:\.([0-9]*))?$")
_CELL_SEPARATOR = re.compile(r"[,;\t]")


def last_line_cut_off(text: str, rows: int = 3) -> bool:
    """True when ``text``'s last line looks cut off mid-row (a file truncated while written or copied).

    A row table ends with a line break; a last line without one is cut off when it has fewer cells than the
    ``rows`` rows before it, or a number with fewer decimals than that column holds in all of them (exports
    write fixed decimals: ``2.999000,7`` after ``2.998000,712.345678``). A complete last row without its line
    break is accepted, as are files too short or too irregular to tell.
    """
    if not text or text.endswith(("\n", "\r")):
        return False
    lines = [line for line in text.splitlines() if line.strip()]
    if len(lines) < rows + 1:
        return False
    last, before = lines[-1], lines[-rows - 1:-1]

    def cells(line: str) -> list[str]:
        return [c.strip() for c in _CELL_SEPARATOR.split(line.strip())]

    prev = [cells(line) for line in before]
    width = len(prev[0])
    if any(len(p) != width for p in prev):
        return False
    got = cells(last)
    if len(got) < width:
        return True
    for col, cell in enumerate(got[:width]):
        m = _PLAIN_NUMBER.match(cell)
        above = [_PLAIN_NUMBER.match(p[col]) for p in prev]
        if m is None or not all(above):
            continue
        decimals = {len(a.group(1) or "") for a in above}
        if len(decimals) == 1 and len(m.group(1) or "") < decimals.pop():
            return True
    return False


def atomic_savez(path: str | Path, **arrays: np.ndarray) -> None:
    """Save arrays to an uncompressed ``.npz`` atomically (load with ``allow_pickle=False``)."""
    buf = io.BytesIO()
    np.savez(buf, **{k: np.asarray(v) for k, v in arrays.items()})
    atomic_write_bytes(path, buf.getvalue())


def atomic_write_png(path: str | Path, fig: Any, dpi: int = 110) -> Path:
    """Render the matplotlib figure ``fig`` as a PNG and write it atomically; returns ``Path(path)``.

    The figure stays open: a pyplot figure is closed by the caller (a bare ``Figure`` needs no closing).
    """
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    atomic_write_bytes(path, buf.getvalue())
    return Path(path)


# -- reading YAML the user wrote ------------------------------------------------------------------
#: Most nodes a YAML document may expand to through its aliases (a config has a few hundred).
YAML_MAX_NODES = 100_000

_FLOAT_12 = re.compile(r"""^[-+]?(?:
      (?:[0-9][0-9_]*\.[0-9_]*|\.[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)?
    | [0-9][0-9_]*[eE][-+]?[0-9]+
    | \.(?:inf|Inf|INF)
    | \.(?:nan|NaN|NAN))$""", re.X)


class YAMLInputError(ValueError):
    """A YAML file or value that cannot be read safely; the message names the source and the line.

    Attributes:
        alias_bomb: the text is valid YAML but its aliases expand too far or refer to themselves.
    """

    def __init__(self, message: str, alias_bomb: bool = False) -> None:
        super().__init__(message)
        self.alias_bomb = alias_bomb


class _Loader(yaml.SafeLoader):
    """PyYAML's safe loader with YAML 1.2's float forms (``8e-2``, ``1e12``) and no alias bombs."""


# Replace the YAML 1.1 float resolver (which needs a dot: "8e-2" stays a string) by YAML 1.2's.
_Loader.yaml_implicit_resolvers = {
    k: [(tag, rx) for tag, rx in v if tag != "tag:yaml.org,2002:float"]
    for k, v in yaml.SafeLoader.yaml_implicit_resolvers.items()
}
_Loader.add_implicit_resolver("tag:yaml.org,2002:float", _FLOAT_12, list("-+0123456789."))


def _float_12(loader: yaml.SafeLoader, node: yaml.ScalarNode) -> float:
    text = str(loader.construct_scalar(node)).replace("_", "").lower()
    if text.lstrip("+-") == ".inf":
        return -math.inf if text.startswith("-") else math.inf
    if text.lstrip("+-") == ".nan":
        return math.nan
    return float(text)


_Loader.add_constructor("tag:yaml.org,2002:float", _float_12)


def _expanded_size(node: yaml.Node, source: str, limit: int) -> int:
    """Nodes ``node`` stands for once every alias is expanded; raises past ``limit`` or on a cycle."""
    sizes: dict[int, int] = {}
    active: set[int] = set()

    def size(n: yaml.Node) -> int:
        key = id(n)
        if key in sizes:
            return sizes[key]
        if key in active:
            line = n.start_mark.line + 1 if n.start_mark is not None else "?"
            raise YAMLInputError(f"{source}: line {line}: a recursive alias (a node containing itself) is refused",
                                 alias_bomb=True)
        active.add(key)
        total = 1
        if isinstance(n, yaml.SequenceNode):
            total += sum(size(c) for c in n.value)
        elif isinstance(n, yaml.MappingNode):
            total += sum(size(k) + size(v) for k, v in n.value)
        active.discard(key)
        if total > limit:
            line = n.start_mark.line + 1 if n.start_mark is not None else "?"
            raise YAMLInputError(f"{source}: line {line}: the YAML aliases (*name) here expand to more than "
                                 f"{limit} nodes; refused (an alias bomb?); write the values out instead",
                                 alias_bomb=True)
        sizes[key] = total
        return total

    return size(node)


def _no_duplicate_keys(node: yaml.Node, source: str) -> None:
    """Refuse a mapping that names a key twice (PyYAML lets the last win silently), naming both lines."""
    seen_nodes: set[int] = set()
    stack = [node]
    while stack:
        n = stack.pop()
        if id(n) in seen_nodes:
            continue
        seen_nodes.add(id(n))
        if isinstance(n, yaml.MappingNode):
            first: dict[tuple[str, str], int] = {}
            for k, v in n.value:
                if isinstance(k, yaml.ScalarNode) and k.tag != "tag:yaml.org,2002:merge":
                    line = k.start_mark.line + 1
                    if (k.tag, k.value) in first:
                        raise YAMLInputError(f"{source}: line {line}: key {k.value!r} is given twice (first on line "
                                             f"{first[(k.tag, k.value)]}); keep one of them")
                    first[(k.tag, k.value)] = line
                stack += [k, v]
        elif isinstance(n, yaml.SequenceNode):
            stack += n.value


def load_yaml(text: str, source: str = "<yaml>", max_nodes: int = YAML_MAX_NODES) -> Any:
    """Parse YAML the user wrote: safe tags only, YAML 1.2 numbers, aliases bounded.

    Numbers follow YAML 1.2 / JSON (``8e-2`` and ``1e12`` are floats, not strings); booleans and the
    rest stay as PyYAML's safe loader reads them. A document whose aliases expand beyond
    ``max_nodes`` nodes, or refer to themselves, is refused before anything is built.

    Raises:
        YAMLInputError: not valid YAML (with the line), an alias bomb, or a key given twice in one mapping
            (naming both lines), naming ``source``.
    """
    loader = _Loader(text)
    try:
        node = loader.get_single_node()
        if node is None:
            return None
        _expanded_size(node, source, max_nodes)
        _no_duplicate_keys(node, source)
        return loader.construct_document(node)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" line {mark.line + 1}:" if mark is not None else ""
        raise YAMLInputError(f"{source}:{where} not valid YAML ({getattr(exc, 'problem', None) or exc})") from None
    finally:
        loader.dispose()
