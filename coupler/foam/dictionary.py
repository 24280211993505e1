"""OpenFOAM dictionary files (``FoamFile``): a parser and a writer, without PyFoam.

The format is OpenFOAM's token stream: ``keyword value;`` entries, sub-dictionaries
``name { ... }``, lists ``( ... )`` (optionally preceded by their size), dimension sets
``[0 1 -1 0 0 0 0]``, ``uniform`` and ``nonuniform List<T>`` fields, quoted strings, ``$macros``
and ``#directives``. A field list in a ``format binary`` file is its size, ``(``, the raw
little-endian values (``arch "LSB;label=32;scalar=64"``) and ``)``.

Python representation
---------------------
=====================  ============================================================
OpenFOAM               Python
=====================  ============================================================
``name { ... }``       :class:`dict` (insertion order kept, written back in order)
``a b c;``             :class:`tuple` of the tokens (one token: the token itself)
``word``               :class:`str`
``"quoted"``           :class:`Quoted` (a :class:`str` that is written with quotes)
``12`` / ``1e-06``     :class:`int` / :class:`float`
``( ... )``            :class:`list`
``[0 1 -1 0 0 0 0]``   :class:`Dimensions`
``uniform X``          :class:`Uniform`
``nonuniform List<T>`` :class:`Nonuniform` (values in a numpy array)
``$name;``             key ``"$name"`` with value ``()``
``#include "f"``       key ``"#include"`` with value ``Quoted("f")``
=====================  ============================================================
"""

from __future__ import annotations

import gzip
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from coupler.errors import CouplerError

__all__ = [
    "BINARY_ARCH",
    "COMPONENTS",
    "Dimensions",
    "FoamFile",
    "Nonuniform",
    "Quoted",
    "Uniform",
    "format_value",
    "quote",
    "parse_foam",
    "read_foam_file",
    "write_foam_file",
    "dumps_foam",
]

#: The binary layout this module reads and writes (label 32 bit, scalar 64 bit, little endian).
BINARY_ARCH = "LSB;label=32;scalar=64"

#: Number of scalar components of each OpenFOAM primitive type.
COMPONENTS: dict[str, int] = {
    "scalar": 1,
    "vector": 3,
    "sphericalTensor": 1,
    "symmTensor": 6,
    "tensor": 9,
    "label": 1,
}

_BANNER = (
    "/*--------------------------------*- C++ -*----------------------------------*\\\n"
    "  =========                 |\n"
    "  \\\\      /  F ield         | OpenFOAM: The Open Source CFD Toolbox\n"
    "   \\\\    /   O peration     |\n"
    "    \\\\  /    A nd           | Written by coupler (coupler.foam.dictionary)\n"
    "     \\\\/     M anipulation  |\n"
    "\\*---------------------------------------------------------------------------*/\n"
)
_SEPARATOR = "// * * * * * * * * * * * * * * * * * * * * * * * * * * * * * * * * * * * * * //\n"


class Quoted(str):
    """A string that OpenFOAM reads as a quoted string (or a regular-expression keyword)."""

    __slots__ = ()


@dataclass(frozen=True)
class Dimensions:
    """An OpenFOAM dimension set: exponents of kg, m, s, K, mol, A, cd (5 or 7 of them)."""

    exponents: tuple[float, ...]

    def __post_init__(self) -> None:
        if len(self.exponents) not in (5, 7):
            raise CouplerError(f"dimension set needs 5 or 7 exponents, got {len(self.exponents)}")


@dataclass(frozen=True)
class Uniform:
    """``uniform X``: one value for every cell or face (a float or a tuple of components)."""

    value: float | tuple[float, ...]


@dataclass(frozen=True, eq=False)
class Nonuniform:
    """``nonuniform List<kind> N (...)``: one value per cell or face.

    Parameters
    ----------
    values
        Array of shape (N,) for scalars and labels, (N, k) for k-component types.
    kind
        OpenFOAM type name: ``scalar``, ``vector``, ``symmTensor``, ``tensor``, ``label``.
        ``None`` only for an empty list whose type the file did not say (binary ``nonuniform 0``).
    """

    values: npt.NDArray[Any]
    kind: str | None = "scalar"

    def __post_init__(self) -> None:
        if self.kind is not None and self.kind not in COMPONENTS:
            raise CouplerError(f"unknown field type List<{self.kind}>; known: {sorted(COMPONENTS)}")


@dataclass
class FoamFile:
    """A parsed file: its ``FoamFile`` header (empty if absent) and its body."""

    header: dict[str, Any] = field(default_factory=dict)
    body: dict[str, Any] | list[Any] = field(default_factory=dict)

    @property
    def binary(self) -> bool:
        return str(self.header.get("format", "ascii")) == "binary"


# ----------------------------------------------------------------------------------------------
# Tokenizer and parser
# ----------------------------------------------------------------------------------------------

_PUNCT = frozenset(b"{}()[];")
_SPACE = frozenset(b" \t\r\n\f\v")
_NUMBER = re.compile(rb"[-+]?(\d+\.?\d*([eE][-+]?\d+)?|\.\d+([eE][-+]?\d+)?|inf|nan)\Z", re.IGNORECASE)
_LIST_TYPE = re.compile(r"List<(\w+)>\Z")


class _Punct(str):
    """A punctuation token, distinct from a word that happens to be the same character."""

    __slots__ = ()


class _Parser:
    def __init__(self, data: bytes, source: str, binary: bool) -> None:
        self.data = data
        self.pos = 0
        self.source = source
        self.binary = binary

    # -- errors ------------------------------------------------------------------------------
    def error(self, reason: str, pos: int | None = None) -> CouplerError:
        where = self.pos if pos is None else pos
        line = self.data.count(b"\n", 0, where) + 1
        return CouplerError(f"{self.source}:{line}: {reason}")

    # -- low level ---------------------------------------------------------------------------
    def skip_space(self) -> None:
        data, n = self.data, len(self.data)
        while self.pos < n:
            c = data[self.pos]
            if c in _SPACE:
                self.pos += 1
            elif data.startswith(b"//", self.pos):
                end = data.find(b"\n", self.pos)
                self.pos = n if end < 0 else end + 1
            elif data.startswith(b"/*", self.pos):
                end = data.find(b"*/", self.pos + 2)
                if end < 0:
                    raise self.error("unterminated /* comment")
                self.pos = end + 2
            else:
                return

    def at_end(self) -> bool:
        self.skip_space()
        return self.pos >= len(self.data)

    def peek(self) -> Any:
        save = self.pos
        tok = self.token()
        self.pos = save
        return tok

    def token(self) -> Any:
        """Next token: _Punct, Quoted, int, float or str (word, $macro, #directive)."""
        self.skip_space()
        data = self.data
        if self.pos >= len(data):
            raise self.error("unexpected end of file")
        c = data[self.pos]
        if c in _PUNCT:
            self.pos += 1
            return _Punct(chr(c))
        if c == 0x22:  # '"'
            start = self.pos + 1
            i = start
            while True:
                i = data.find(b'"', i)
                if i < 0:
                    raise self.error("unterminated quoted string", start - 1)
                if data[i - 1] != 0x5C:  # not escaped
                    break
                i += 1
            self.pos = i + 1
            return Quoted(data[start:i].decode("utf-8").replace('\\"', '"'))
        # a word: runs to space or punctuation, but may hold balanced (...) as in div(phi,U)
        start = self.pos
        depth = 0
        n = len(data)
        i = start
        while i < n:
            ch = data[i]
            if ch in _SPACE or ch in b"{};\"[]":
                break
            if ch == 0x28:  # (
                if i == start or (depth == 0 and data[start:i].isdigit()):
                    break  # "(" opens a list, also right after a size as in 1(wall) or 0()
                depth += 1
            elif ch == 0x29:  # )
                if depth == 0:
                    break
                depth -= 1
            i += 1
        if i == start:
            raise self.error(f"unexpected character {chr(c)!r}")
        self.pos = i
        raw = data[start:i]
        if _NUMBER.match(raw):
            text = raw.decode("ascii")
            try:
                return int(text)
            except ValueError:
                return float(text)
        return raw.decode("utf-8")

    def expect(self, punct: str) -> None:
        pos = self.pos
        tok = self.token()
        if not (isinstance(tok, _Punct) and tok == punct):
            raise self.error(f"expected {punct!r}, found {tok!r}", pos)

    # -- grammar -----------------------------------------------------------------------------
    def parse_dict_body(self, closing: str | None) -> dict[str, Any]:
        result: dict[str, Any] = {}
        while True:
            self.skip_space()
            if self.pos >= len(self.data):
                if closing is None:
                    return result
                raise self.error(f"missing {closing!r} at end of file")
            pos = self.pos
            key = self.token()
            if isinstance(key, _Punct):
                if key == closing:
                    return result
                raise self.error(f"expected a keyword, found {key!r}", pos)
            if isinstance(key, int | float):
                raise self.error(f"expected a keyword, found the number {key!r}", pos)
            if isinstance(key, str) and key.startswith("#") and not isinstance(key, Quoted):
                result[self._unique(result, key)] = self.parse_directive()
                continue
            nxt = self.peek()
            if isinstance(nxt, _Punct) and nxt == "{":
                self.token()
                result[key] = self.parse_dict_body("}")
            else:
                result[key] = self.parse_value_until_semicolon()

    @staticmethod
    def _unique(result: dict[str, Any], key: str) -> str:
        if key not in result:
            return key
        i = 1
        while f"{key} {i}" in result:
            i += 1
        return f"{key} {i}"

    def parse_directive(self) -> Any:
        """Arguments of a #directive: the rest of the line (a ';' ends it too)."""
        end_line = self.data.find(b"\n", self.pos)
        end_line = len(self.data) if end_line < 0 else end_line
        items: list[Any] = []
        while True:
            self.skip_space()
            if self.pos >= end_line or self.pos >= len(self.data):
                break
            tok = self.token()
            if isinstance(tok, _Punct) and tok == ";":
                break
            items.append(tok)
        if not items:
            return ()
        return items[0] if len(items) == 1 else tuple(items)

    def parse_value_until_semicolon(self) -> Any:
        items: list[Any] = []
        while True:
            pos = self.pos
            self.skip_space()
            if self.pos >= len(self.data):
                raise self.error("missing ';' at end of file", pos)
            tok = self.peek()
            if isinstance(tok, _Punct):
                if tok == ";":
                    self.token()
                    break
                if tok in "}])":
                    raise self.error(f"missing ';' before {tok!r}", self.pos)
            items.append(self.parse_item())
        if not items:
            return ()
        if isinstance(items[0], str) and not isinstance(items[0], Quoted) and items[0] == "uniform":
            if len(items) != 2:
                raise self.error("'uniform' takes exactly one value")
            return Uniform(_as_uniform_value(items[1], self))
        return items[0] if len(items) == 1 else tuple(items)

    def parse_item(self) -> Any:
        pos = self.pos
        tok = self.token()
        if isinstance(tok, _Punct):
            if tok == "(":
                return self.parse_list_body()
            if tok == "[":
                return self.parse_dimensions()
            if tok == "{":
                return self.parse_dict_body("}")
            raise self.error(f"unexpected {tok!r}", pos)
        if tok == "nonuniform" and not isinstance(tok, Quoted):
            return self.parse_nonuniform()
        if isinstance(tok, int):
            # a sized list "N ( ... )" or "N{value}"
            nxt = self.peek()
            if isinstance(nxt, _Punct) and nxt == "(":
                self.token()
                items = self.parse_list_body()
                if len(items) != tok:
                    raise self.error(f"list announces {tok} entries but holds {len(items)}", pos)
                return items
        return tok

    def parse_list_body(self) -> list[Any]:
        items: list[Any] = []
        while True:
            self.skip_space()
            if self.pos >= len(self.data):
                raise self.error("missing ')' at end of file")
            tok = self.peek()
            if isinstance(tok, _Punct) and tok == ")":
                self.token()
                return items
            item = self.parse_item()
            if isinstance(item, str) and not isinstance(item, Quoted):
                nxt = self.peek()
                if isinstance(nxt, _Punct) and nxt == "{":
                    self.token()
                    item = (item, self.parse_dict_body("}"))  # "name { ... }" as in polyMesh/boundary
            items.append(item)

    def parse_dimensions(self) -> Dimensions:
        values: list[float] = []
        while True:
            pos = self.pos
            tok = self.token()
            if isinstance(tok, _Punct) and tok == "]":
                break
            if not isinstance(tok, int | float):
                raise self.error(f"dimension exponent must be a number, found {tok!r}", pos)
            values.append(tok)
        if len(values) not in (5, 7):
            raise self.error(f"dimension set needs 5 or 7 exponents, got {len(values)}")
        return Dimensions(tuple(values))

    def parse_nonuniform(self) -> Nonuniform:
        pos = self.pos
        tok = self.token()
        kind: str | None = None
        if isinstance(tok, str) and not isinstance(tok, _Punct):
            m = _LIST_TYPE.match(tok)
            if not m or m.group(1) not in COMPONENTS:
                raise self.error(f"unknown field list type {tok!r}; known: List<{'|'.join(COMPONENTS)}>", pos)
            kind = m.group(1)
            pos = self.pos
            tok = self.token()
        if not isinstance(tok, int) or tok < 0:
            raise self.error(f"expected the list size after 'nonuniform', found {tok!r}", pos)
        size = tok
        ncomp = COMPONENTS[kind] if kind else 1
        dtype = np.int32 if kind == "label" else np.float64
        shape: tuple[int, ...] = (size,) if ncomp == 1 else (size, ncomp)
        self.skip_space()
        if size == 0 and (self.pos >= len(self.data) or self.data[self.pos] != 0x28):
            return Nonuniform(np.zeros(shape, dtype=dtype), kind)  # binary writes "nonuniform 0"
        self.expect("(")
        if self.binary and size > 0:
            nbytes = size * ncomp * np.dtype(dtype).itemsize
            start = self.pos
            end = start + nbytes
            if end >= len(self.data) or self.data[end] != 0x29:
                raise self.error(f"binary List<{kind}> of {size} entries is truncated or corrupt", start)
            values = np.frombuffer(self.data, dtype=np.dtype(dtype).newbyteorder("<"), count=size * ncomp,
                                   offset=start).astype(dtype)
            self.pos = end + 1
            return Nonuniform(values.reshape(shape), kind)
        # ASCII: everything up to the entry's ';' (numbers hold no ';')
        start = self.pos
        semi = self.data.find(b";", start)
        if semi < 0:
            raise self.error("missing ';' after a nonuniform list", start)
        segment = self.data[start:semi].rstrip()
        if not segment.endswith(b")"):
            raise self.error("nonuniform list is not closed by ')'", semi)
        body = segment[:-1]
        if ncomp > 1:
            body = body.replace(b"(", b" ").replace(b")", b" ")
        words = body.split()
        try:
            flat = np.array(words, dtype=np.float64)
        except ValueError as exc:
            raise self.error(f"non-numeric entry in nonuniform list: {exc}", start) from None
        if flat.size != size * ncomp:
            raise self.error(f"nonuniform list announces {size} entries of {ncomp} components "
                             f"but holds {flat.size} numbers", start)
        self.pos = start + len(segment)
        return Nonuniform(flat.astype(dtype).reshape(shape), kind)


def _as_uniform_value(item: Any, parser: _Parser) -> float | tuple[float, ...]:
    if isinstance(item, int | float):
        return item
    if isinstance(item, list) and all(isinstance(v, int | float) for v in item):
        return tuple(item)
    raise parser.error(f"'uniform' value must be a number or a tuple of numbers, found {item!r}")


def parse_foam(data: bytes | str, source: str = "<string>") -> FoamFile:
    """Parse the text (or bytes) of an OpenFOAM file.

    Parameters
    ----------
    data
        File content. Binary field lists need ``bytes`` and a ``format binary`` header.
    source
        Name used in error messages (``source:line: reason``).

    Returns
    -------
    FoamFile
        Header and body. The body is a dict, or a list for list files such as
        ``constant/polyMesh/boundary`` (``N ( name { ... } ... )``).

    Raises
    ------
    CouplerError
        With the file name, line and reason, on malformed input.
    """
    raw = data.encode("utf-8") if isinstance(data, str) else bytes(data)
    parser = _Parser(raw, source, binary=False)
    header: dict[str, Any] = {}
    if not parser.at_end():
        save = parser.pos
        tok = parser.token()
        if tok == "FoamFile" and not isinstance(tok, Quoted):
            parser.expect("{")
            header = parser.parse_dict_body("}")
        else:
            parser.pos = save
    fmt = str(header.get("format", "ascii"))
    if fmt not in ("ascii", "binary"):
        raise parser.error(f"FoamFile format must be ascii or binary, found {fmt!r}")
    if fmt == "binary":
        arch = str(header.get("arch", BINARY_ARCH)).replace(" ", "")
        if arch != BINARY_ARCH:
            raise parser.error(f"binary arch {arch!r} is not supported (only {BINARY_ARCH!r})")
    parser.binary = fmt == "binary"
    if parser.at_end():
        return FoamFile(header, {})
    save = parser.pos
    first = parser.token()
    second = parser.peek() if not parser.at_end() else None
    parser.pos = save
    if (isinstance(first, int) and isinstance(second, _Punct) and second == "(") or (
        isinstance(first, _Punct) and first == "("
    ):
        body: dict[str, Any] | list[Any] = parser.parse_item()
        if not parser.at_end():
            raise parser.error("unexpected content after the top-level list")
        return FoamFile(header, body)
    return FoamFile(header, parser.parse_dict_body(None))


def read_foam_file(path: str | os.PathLike[str]) -> FoamFile:
    """Read and parse an OpenFOAM file (ASCII or binary; ``name.gz`` is read when ``name`` is absent).

    Raises
    ------
    CouplerError
        If the file is missing or malformed (message names the file and line).
    """
    p = Path(path)
    if not p.exists() and p.with_name(p.name + ".gz").exists():
        p = p.with_name(p.name + ".gz")  # written with writeCompression on
    try:
        data = p.read_bytes()
        if p.suffix == ".gz":
            data = gzip.decompress(data)
    except (OSError, EOFError) as exc:
        raise CouplerError(f"{p}: cannot read OpenFOAM file: {getattr(exc, 'strerror', None) or exc}") from None
    return parse_foam(data, source=str(p))


# ----------------------------------------------------------------------------------------------
# Writer
# ----------------------------------------------------------------------------------------------

_WORD_OK = re.compile(r"[^\s\"{};\[\]()]+(\([^\s\"{};]*\))*[^\s\"{};\[\]()]*\Z")


def _format_number(x: float | int | np.number[Any], precision: int) -> str:
    if isinstance(x, bool | np.bool_):
        return "true" if x else "false"
    if isinstance(x, int | np.integer):
        return str(int(x))
    xf = float(x)
    if np.isfinite(xf) and xf == int(xf) and abs(xf) < 1e15:
        return str(int(xf))
    return repr(xf) if precision >= 17 else format(xf, f".{precision}g")


#: Characters that no quoted string may hold: OpenFOAM keeps a backslash (so ``\\"`` would end the
#: string and let the rest of it be read as entries: ``#calc``, ``#include``, ``$macros``) and
#: refuses a newline inside a string.
_UNQUOTABLE = re.compile(r"[\\\x00-\x1f\x7f]")


def quote(text: str) -> str:
    """``text`` as an OpenFOAM quoted string, ``"`` escaped; a string that cannot be written safely is refused.

    Raises
    ------
    CouplerError
        If ``text`` holds a backslash or a control character (a newline, a tab, ...): OpenFOAM
        would end the string early (and read the rest as entries or directives) or fail on it.
    """
    bad = _UNQUOTABLE.search(text)
    if bad is not None:
        raise CouplerError(f"{text!r}: cannot be written into an OpenFOAM dictionary: it holds {bad.group()!r} "
                           "(no backslash or control character may reach OpenFOAM); choose another name or path")
    return '"' + text.replace('"', '\\"') + '"'


def _format_key(key: str) -> str:
    if isinstance(key, Quoted):
        return quote(key)
    if not key or not _WORD_OK.match(key):
        raise CouplerError(f"keyword {key!r} is not an OpenFOAM word; wrap it in Quoted(...) for a regex key")
    return key


def _format_nonuniform(value: Nonuniform, binary: bool, precision: int) -> bytes:
    kind = value.kind or "scalar"
    ncomp = COMPONENTS[kind]
    dtype = np.int32 if kind == "label" else np.float64
    arr = np.asarray(value.values, dtype=dtype)
    if ncomp == 1:
        if arr.ndim != 1:
            raise CouplerError(f"List<{kind}> values must be 1-d, got shape {arr.shape}")
    elif arr.ndim != 2 or arr.shape[1] != ncomp:
        raise CouplerError(f"List<{kind}> values must have shape (N, {ncomp}), got {arr.shape}")
    n = arr.shape[0]
    head = f"nonuniform List<{kind}> \n{n}\n(".encode()
    if binary:
        return head + np.ascontiguousarray(arr, dtype=np.dtype(dtype).newbyteorder("<")).tobytes() + b")"
    if n == 0:
        return head + b")"
    # one %-format over the whole list: repr (%r) is the shortest text that reads back exactly
    number = "%d" if kind == "label" else ("%r" if precision >= 17 else f"%.{precision}g")
    row = number if ncomp == 1 else "(" + " ".join([number] * ncomp) + ")"
    flat = arr.ravel().tolist()
    text = ((row + "\n") * n) % tuple(flat)
    return head + b"\n" + text.encode() + b")"


def format_value(value: Any, *, binary: bool = False, precision: int = 17, indent: int = 0) -> bytes:
    """Format one entry value (everything between the keyword and the ``;``) as bytes.

    Parameters
    ----------
    value
        See the module table for the accepted Python types; numpy arrays of shape (N,) or
        (N, 3) are written as lists of numbers / vectors.
    binary
        Write :class:`Nonuniform` lists as raw little-endian bytes.
    precision
        Significant digits of floats in ASCII (17 reproduces a float64 exactly).
    indent
        Indentation level (4 spaces each) for sub-dictionaries inside lists.
    """
    if isinstance(value, Quoted):
        return quote(value).encode()
    if isinstance(value, str):
        # a bare word (from the writer's own code or a template, never a case string): nothing that
        # ends the entry or opens a block, so that a word can never add entries of its own
        if not value or not _WORD_OK.match(value):
            raise CouplerError(f"{value!r} is not an OpenFOAM word; write it as Quoted(...) or a tuple of words")
        return value.encode()
    if isinstance(value, bool | int | float | np.number):
        return _format_number(value, precision).encode()
    if isinstance(value, Dimensions):
        return ("[" + " ".join(_format_number(e, precision) for e in value.exponents) + "]").encode()
    if isinstance(value, Uniform):
        return b"uniform " + format_value(
            list(value.value) if isinstance(value.value, tuple) else value.value, precision=precision
        )
    if isinstance(value, Nonuniform):
        return _format_nonuniform(value, binary, precision)
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, tuple):
        return b" ".join(format_value(v, binary=binary, precision=precision, indent=indent) for v in value)
    if isinstance(value, list):
        if any(isinstance(v, dict) or _is_named_dict(v) for v in value):
            pad = b"    " * indent
            parts = [b"\n" + pad + b"("]
            for v in value:
                if _is_named_dict(v):
                    parts.append(b"\n" + pad + b"    " + _format_key(v[0]).encode() + b"\n" + pad + b"    {\n"
                                 + _format_dict(v[1], binary, precision, indent + 2) + pad + b"    }")
                elif isinstance(v, dict):
                    parts.append(b"\n" + pad + b"    {\n" + _format_dict(v, binary, precision, indent + 2)
                                 + pad + b"    }")
                else:
                    parts.append(b"\n" + pad + b"    " + format_value(v, binary=binary, precision=precision))
            return b"".join(parts) + b"\n" + pad + b")"
        inner = b" ".join(format_value(v, binary=binary, precision=precision, indent=indent) for v in value)
        return b"(" + inner + b")"
    if isinstance(value, dict):
        raise CouplerError("a dictionary value must be written as a sub-dictionary entry")
    raise CouplerError(f"cannot write a value of type {type(value).__name__} to an OpenFOAM file")


def _is_named_dict(v: Any) -> bool:
    return isinstance(v, tuple) and len(v) == 2 and isinstance(v[0], str) and isinstance(v[1], dict)


def _format_dict(d: dict[str, Any], binary: bool, precision: int, indent: int) -> bytes:
    pad = b"    " * indent
    out: list[bytes] = []
    for key, value in d.items():
        k = _format_key(key) if not key.startswith(("#", "$")) else key
        if key.startswith("#"):
            name = key.split(" ")[0]  # "#include 1" -> "#include"
            arg = format_value(value, precision=precision) if value != () else b""
            out.append(pad + name.encode() + (b" " + arg if arg else b"") + b"\n")
        elif isinstance(value, dict):
            out.append(pad + k.encode() + b"\n" + pad + b"{\n" + _format_dict(value, binary, precision, indent + 1)
                       + pad + b"}\n")
        elif value == () and not isinstance(value, Nonuniform):
            out.append(pad + k.encode() + b";\n")
        else:
            text = format_value(value, binary=binary, precision=precision, indent=indent)
            gap = b" " * max(1, 16 - len(k)) if not text.startswith(b"\n") else b""
            out.append(pad + k.encode() + gap + text + b";\n")
    return b"".join(out)


def dumps_foam(foam: FoamFile, *, precision: int = 17) -> bytes:
    """Serialise a :class:`FoamFile` (header + body) to bytes; binary if the header says so."""
    header = dict(foam.header)
    header.setdefault("version", 2.0)
    header.setdefault("format", "ascii")
    binary = str(header["format"]) == "binary"
    if binary:
        header["arch"] = Quoted(BINARY_ARCH)
    order = ["version", "format", "arch", "class", "location", "object"]
    ordered = {k: header[k] for k in order if k in header}
    ordered.update({k: v for k, v in header.items() if k not in ordered})
    if "version" in ordered and float(ordered["version"]) == 2.0:
        ordered["version"] = "2.0"
    out = [_BANNER.encode(), b"FoamFile\n{\n", _format_dict(ordered, False, precision, 1), b"}\n",
           _SEPARATOR.encode(), b"\n"]
    if isinstance(foam.body, dict):
        out.append(_format_dict(foam.body, binary, precision, 0))
    else:
        text = format_value(foam.body, binary=binary, precision=precision).lstrip(b"\n")
        out.append(str(len(foam.body)).encode() + b"\n" + text + b"\n")
    out.append(b"\n// ************************************************************************* //\n")
    return b"".join(out)


def write_foam_file(path: str | os.PathLike[str], foam: FoamFile, *, precision: int = 17) -> Path:
    """Write a :class:`FoamFile` atomically (temporary file + rename); returns the path.

    Parameters
    ----------
    path
        Destination; parent folders are created.
    foam
        Header and body. ``header["format"] == "binary"`` writes field lists as raw bytes.
    precision
        Significant digits of ASCII floats (17 = exact float64).
    """
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_name(p.name + ".coupler-tmp")
    tmp.write_bytes(dumps_foam(foam, precision=precision))
    os.replace(tmp, p)
    return p
