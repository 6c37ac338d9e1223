"""Tolerant parsing of VLM text into boxes and validated JSON.

VLMs wrap JSON in ```json fences, add prose around it, use single quotes or
leave trailing commas. Everything here accepts those forms and nothing else:
any input without a parseable payload raises ``ParseError`` (and only that),
so callers have exactly one failure to handle.
"""

from __future__ import annotations

import ast
import json
import math
import re
from collections.abc import Iterator, Mapping
from typing import Any

from hint.types import Box

QWEN_SCALE = 1000.0  # Qwen3-VL boxes are normalised to 0..1000
MAX_TEXT = 8_000  # longer replies are not a box list; bounds the scan cost
MAX_CANDIDATES = 64  # opening brackets tried per reply (bounds worst-case scans)

_FENCE = re.compile(r"```(?:json|JSON)?\s*(.*?)```", re.DOTALL)
_TRAILING_COMMA = re.compile(r",\s*([\]}])")


class ParseError(ValueError):
    """The text holds no payload of the expected shape."""


def _spans(text: str) -> Iterator[str]:
    """Balanced ``[...]`` / ``{...}`` spans, outermost first, quote-aware."""
    tried = 0
    i = 0
    n = len(text)
    while i < n and tried < MAX_CANDIDATES:
        if text[i] not in "[{":
            i += 1
            continue
        tried += 1
        stack: list[str] = []
        quote = ""
        j = i
        end = -1
        while j < n:
            c = text[j]
            if quote:
                if c == "\\":
                    j += 1
                elif c == quote:
                    quote = ""
            elif c in "\"'":
                quote = c
            elif c in "[{":
                stack.append("]" if c == "[" else "}")
            elif c in "]}":
                if not stack or stack.pop() != c:
                    break
                if not stack:
                    end = j
                    break
            j += 1
        if end >= 0:
            yield text[i : end + 1]
            i = end + 1
        else:
            i += 1


def _load(candidate: str) -> Any:
    """JSON, then JSON without trailing commas, then a Python literal (single quotes)."""
    for attempt in (candidate, _TRAILING_COMMA.sub(r"\1", candidate)):
        try:
            return json.loads(attempt)
        except (ValueError, RecursionError):
            pass
    pythonic = re.sub(r"\btrue\b", "True", candidate)
    pythonic = re.sub(r"\bfalse\b", "False", pythonic)
    pythonic = re.sub(r"\bnull\b", "None", pythonic)
    try:
        return ast.literal_eval(pythonic)
    except (ValueError, SyntaxError, TypeError, MemoryError, RecursionError):
        raise ParseError("not JSON or a Python literal") from None


def iter_payloads(text: str) -> Iterator[Any]:
    """Every JSON-like value found in ``text``: fenced blocks first, then bare spans."""
    if not isinstance(text, str):
        raise ParseError(f"expected text, got {type(text).__name__}")
    text = text[:MAX_TEXT]
    sources = [m.group(1) for m in _FENCE.finditer(text)] + [text]
    for source in sources:
        for span in _spans(source):
            try:
                yield _load(span)
            except ParseError:
                continue


def _finite(v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise ParseError(f"box coordinate {v!r} is not a number")
    try:
        v = float(v)
    except OverflowError:
        raise ParseError("box coordinate is too large") from None
    if not math.isfinite(v):
        raise ParseError(f"box coordinate {v!r} is not finite")
    return v


def _to_box(raw: Any, width: int, height: int, scale: float) -> Box | None:
    """One 0..scale ``[x1, y1, x2, y2]`` -> a clamped pixel Box, None if it has no area."""
    if not isinstance(raw, list | tuple) or len(raw) != 4:
        raise ParseError(f"bbox_2d must be 4 numbers, got {raw!r}"[:200])
    x1, y1, x2, y2 = (_finite(v) for v in raw)
    x1, x2 = sorted((x1, x2))  # models sometimes emit corners in the other order
    y1, y2 = sorted((y1, y2))

    def px(v: float, size: int) -> float:
        return min(max(v / scale * size, 0.0), float(size))

    x1, x2, y1, y2 = px(x1, width), px(x2, width), px(y1, height), px(y2, height)
    if not (x1 < x2 and y1 < y2):
        return None  # degenerate or fully outside the image: marks nothing
    return Box(x1, y1, x2, y2)


def _box_list(value: Any, width: int, height: int, scale: float) -> list[Box]:
    if isinstance(value, Mapping):
        value = [value]
    if not isinstance(value, list):
        raise ParseError("not a list of boxes")
    boxes = []
    for item in value:
        if not isinstance(item, Mapping) or "bbox_2d" not in item:
            raise ParseError(f"list item {item!r} has no 'bbox_2d'"[:200])
        box = _to_box(item["bbox_2d"], width, height, scale)
        if box is not None:
            boxes.append(box)
    return boxes


def parse_bbox_2d(text: str, width: int, height: int, scale: float = QWEN_SCALE) -> list[Box]:
    """Qwen's ``[{"bbox_2d": [x1, y1, x2, y2]}, ...]`` (0..1000) -> pixel boxes.

    Accepts fences, surrounding prose, single quotes and trailing commas; a bare
    ``{"bbox_2d": ...}`` counts as a one-box list. Coordinates are clamped to the
    ``width`` x ``height`` image and corner order is normalised; a box with no
    area left after clamping is dropped. ``[]`` means "not visible" and gives an
    empty list. Raises ``ParseError`` when no box list can be read.
    """
    if width <= 0 or height <= 0:
        raise ValueError(f"image size must be positive, got {width}x{height}")
    last = "no JSON list or object found"
    for payload in iter_payloads(text):
        try:
            return _box_list(payload, width, height, scale)
        except ParseError as e:
            last = str(e)
    raise ParseError(f"no bbox_2d list in VLM output ({last}): {text[:120]!r}")


def parse_json(text: str, schema: Mapping[str, Any]) -> Any:
    """The first JSON-like value in ``text`` that satisfies ``schema`` (see ``validate``)."""
    last = "no JSON value found"
    for payload in iter_payloads(text):
        try:
            validate(payload, schema)
            return payload
        except ParseError as e:
            last = str(e)
    # a bare string answer (e.g. the spelling word) is valid for a string schema
    if schema.get("type") == "string" and isinstance(text, str):
        word = text.strip().strip("`'\"").strip()
        try:
            validate(word, schema)
            return word
        except ParseError as e:
            last = str(e)
    raise ParseError(f"VLM output does not match the schema ({last}): {str(text)[:120]!r}")


_TYPES: dict[str, tuple[type, ...]] = {
    "object": (Mapping,),
    "array": (list, tuple),
    "string": (str,),
    "number": (int, float),
    "integer": (int,),
    "boolean": (bool,),
}


def validate(value: Any, schema: Mapping[str, Any], where: str = "$") -> None:
    """Check ``value`` against the JSON-Schema subset the plan schemas use.

    Supported: ``type``, ``enum``, ``pattern``, ``minLength``, ``properties``,
    ``required``, ``additionalProperties: false``, ``items``, ``minItems``,
    ``maxItems``. Raises ``ParseError`` naming the JSON path of the first problem.
    """
    kind = schema.get("type")
    if kind is not None:
        ok = isinstance(value, _TYPES[kind])
        if kind in ("number", "integer") and isinstance(value, bool):
            ok = False
        if not ok:
            raise ParseError(f"{where}: expected {kind}, got {type(value).__name__}")
    if "enum" in schema and value not in schema["enum"]:
        raise ParseError(f"{where}: {value!r} not one of {schema['enum']}")
    if isinstance(value, str):
        if len(value) < schema.get("minLength", 0):
            raise ParseError(f"{where}: string shorter than {schema['minLength']}")
        if "pattern" in schema and not re.fullmatch(schema["pattern"], value):
            raise ParseError(f"{where}: {value!r} does not match {schema['pattern']}")
    if isinstance(value, Mapping):
        props = schema.get("properties", {})
        for key in schema.get("required", ()):
            if key not in value:
                raise ParseError(f"{where}: missing key '{key}'")
        if schema.get("additionalProperties") is False:
            extra = sorted(set(value) - set(props))
            if extra:
                raise ParseError(f"{where}: unexpected keys {extra}")
        for key, sub in props.items():
            if key in value:
                validate(value[key], sub, f"{where}.{key}")
    if isinstance(value, list | tuple):
        if len(value) < schema.get("minItems", 0):
            raise ParseError(f"{where}: fewer than {schema['minItems']} items")
        if "maxItems" in schema and len(value) > schema["maxItems"]:
            raise ParseError(f"{where}: more than {schema['maxItems']} items")
        if "items" in schema:
            for i, item in enumerate(value):
                validate(item, schema["items"], f"{where}[{i}]")
