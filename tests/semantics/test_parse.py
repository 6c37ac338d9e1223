import json

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hint.semantics.parse import ParseError, parse_bbox_2d, parse_json, validate
from hint.types import Box

W, H = 640, 480


def test_paper_format_scales_0_1000_to_pixels():
    (box,) = parse_bbox_2d('[{"bbox_2d":[100,250,500,750]}]', W, H)
    assert box.as_xyxy() == pytest.approx((64, 120, 320, 360))


@pytest.mark.parametrize(
    "text",
    [
        '```json\n[{"bbox_2d": [100, 250, 500, 750]}]\n```',
        'Sure! Here is the box: [{"bbox_2d":[100,250,500,750]}] Hope it helps.',
        "[{'bbox_2d': [100, 250, 500, 750]}]",
        '[{"bbox_2d": [100, 250, 500, 750],},]',
        '{"bbox_2d": [100, 250, 500, 750]}',
        '[{"bbox_2d": [500, 750, 100, 250], "label": "apple"}]',  # corners swapped
        'first [not json] then ```json\n[{"bbox_2d":[100,250,500,750]}]```',
    ],
)
def test_tolerated_forms(text):
    (box,) = parse_bbox_2d(text, W, H)
    assert box.as_xyxy() == pytest.approx((64, 120, 320, 360))


def test_empty_list_means_absent_and_boxes_are_clamped():
    assert parse_bbox_2d("[]", W, H) == []
    assert parse_bbox_2d("```json\n[]\n```", W, H) == []
    (box,) = parse_bbox_2d('[{"bbox_2d":[-50,-10,1200,1001]}]', W, H)
    assert box.as_xyxy() == (0, 0, W, H)
    # zero area after clamping marks nothing
    assert parse_bbox_2d('[{"bbox_2d":[1100,10,1200,20]}]', W, H) == []
    two = parse_bbox_2d('[{"bbox_2d":[0,0,10,10]},{"bbox_2d":[20,20,30,30]}]', W, H)
    assert len(two) == 2


@pytest.mark.parametrize(
    "text",
    [
        "",
        "no box here",
        "{}",
        '[{"box": [1, 2, 3, 4]}]',
        '[{"bbox_2d": [1, 2, 3]}]',
        '[{"bbox_2d": ["a", 2, 3, 4]}]',
        '[{"bbox_2d": [NaN, 2, 3, 4]}]',
        '[{"bbox_2d": [true, 2, 3, 4]}]',
        "[1, 2, 3, 4]",
        '[{"bbox_2d": [1, 2, 3, 4]',
    ],
)
def test_unparseable_raises_parse_error(text):
    with pytest.raises(ParseError):
        parse_bbox_2d(text, W, H)


@settings(max_examples=300, deadline=None)
@given(st.text(max_size=200))
def test_arbitrary_text_gives_boxes_or_parse_error(text):
    try:
        boxes = parse_bbox_2d(text, W, H)
    except ParseError:
        return
    for b in boxes:
        assert isinstance(b, Box)
        assert 0 <= b.x1 < b.x2 <= W and 0 <= b.y1 < b.y2 <= H


_coord = st.one_of(
    st.integers(-(10**6), 10**6), st.floats(allow_nan=True, allow_infinity=True), st.booleans()
)
_junk_json = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=5),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner),
    max_leaves=10,
)


@settings(max_examples=300, deadline=None)
@given(
    st.lists(
        st.one_of(
            st.fixed_dictionaries({"bbox_2d": st.lists(_coord, min_size=0, max_size=6)}),
            _junk_json,
        ),
        max_size=4,
    ),
    st.text(max_size=20),
    st.text(max_size=20),
    st.booleans(),
)
def test_structured_payloads_in_noise(items, before, after, fenced):
    body = json.dumps(items, allow_nan=True)
    text = f"{before}```json\n{body}\n```{after}" if fenced else f"{before}{body}{after}"
    try:
        boxes = parse_bbox_2d(text, W, H)
    except ParseError:
        return
    for b in boxes:
        assert 0 <= b.x1 < b.x2 <= W and 0 <= b.y1 < b.y2 <= H


@settings(max_examples=200, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.integers(0, 1000), st.integers(0, 1000), st.integers(0, 1000), st.integers(0, 1000)
        ),
        max_size=5,
    )
)
def test_valid_boxes_round_trip(coords):
    text = json.dumps([{"bbox_2d": list(c)} for c in coords])
    boxes = parse_bbox_2d(text, W, H)
    kept = [c for c in coords if c[0] != c[2] and c[1] != c[3]]
    assert len(boxes) == len(kept)
    for b, (x1, y1, x2, y2) in zip(boxes, kept, strict=True):
        assert b.x1 == pytest.approx(min(x1, x2) / 1000 * W)
        assert b.y2 == pytest.approx(max(y1, y2) / 1000 * H)


SCHEMA = {
    "type": "object",
    "properties": {
        "label": {"type": "string", "minLength": 1},
        "category": {"type": "string", "enum": ["fruit", "vegetable"]},
    },
    "required": ["label", "category"],
    "additionalProperties": False,
}


def test_parse_json_validates_and_tolerates_noise():
    text = "The object is:\n```json\n{'label': 'mango', 'category': 'fruit',}\n```"
    assert parse_json(text, SCHEMA) == {"label": "mango", "category": "fruit"}
    with pytest.raises(ParseError, match="category"):
        parse_json('{"label": "mango", "category": "meat"}', SCHEMA)
    with pytest.raises(ParseError, match="unexpected keys"):
        parse_json('{"label": "mango", "category": "fruit", "x": 1}', SCHEMA)
    word = {"type": "string", "pattern": "[a-z]+"}
    assert parse_json("  cat\n", word) == "cat"
    with pytest.raises(ParseError):
        parse_json("two words", word)


def test_validate_names_the_path():
    schema = {"type": "array", "items": SCHEMA, "minItems": 1}
    with pytest.raises(ParseError, match=r"\$\[1\]: missing key 'category'"):
        validate([{"label": "a", "category": "fruit"}, {"label": "b"}], schema)
    with pytest.raises(ParseError, match="fewer than 1"):
        validate([], schema)


@settings(max_examples=200, deadline=None)
@given(st.text(max_size=200))
def test_parse_json_only_raises_parse_error(text):
    try:
        value = parse_json(text, SCHEMA)
    except ParseError:
        return
    assert set(value) == {"label", "category"}
