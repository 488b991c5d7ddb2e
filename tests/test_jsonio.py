"""jarfix.adapters.jsonio: orjson reads and writes where it gives exactly json's result, json everywhere else."""

import json
import random

import pytest

from jarfix.adapters import jsonio
from jarfix.errors import InputError

TRICKY = [
    1e-5,
    -3.2e-5,
    1e-4,
    9.99e-5,
    1e-7,
    -0.0,
    0.0,
    0.1,
    1e16,
    1.5e300,
    5e-324,
    2**63 - 1,
    -(2**63),
    2**64 - 1,
    2**64,
    -(2**63) - 1,
    10**30,
    123.456,
    "caf\u00e9",
    "\u2028",
    'x\b\f\n\r\t"\\/\x00\x1f\x7f',
    "0.00001",
    "3e-5",
    None,
    True,
    False,
    [],
    {},
    [[]],
    {"": {}},
    "\U0001f600",
]
STYLES = [
    dict(indent=None, separators=(",", ":"), ensure_ascii=True),
    dict(indent=None, separators=(",", ":"), ensure_ascii=False),
    dict(indent=None, separators=(", ", ": "), ensure_ascii=True),
    dict(indent=4, separators=(",", ": "), ensure_ascii=True),
    dict(indent=2, separators=(",", ": "), ensure_ascii=False),
    dict(indent=1, separators=(",", ": "), ensure_ascii=True),
    dict(indent="\t", separators=(",", ": "), ensure_ascii=True),
]


def _written(doc, style, trailing):
    return json.dumps(
        doc, indent=style["indent"], separators=style["separators"], ensure_ascii=style["ensure_ascii"]
    ) + ("\n" if trailing else "")


def test_round_trip_is_byte_identical_for_every_style_and_value(tmp_path):
    rng = random.Random(0)
    src, out = tmp_path / "in.json", tmp_path / "out.json"
    fast = 0
    for trial in range(400):
        doc = {f"k{i}": rng.choice(TRICKY) for i in range(rng.randint(0, 4))}
        doc["nest"] = [rng.choice(TRICKY) for _ in range(rng.randint(0, 3))] + [{"q": rng.choice(TRICKY)}]
        for style in STYLES:
            text = _written(doc, style, trailing=trial % 2 == 0)
            src.write_text(text, encoding="utf-8")
            loaded, found = jsonio.load_json(src)
            assert json.dumps(loaded) == json.dumps(doc)  # the same values, big integers and -0.0 included
            jsonio.dump_json(loaded, out, found)
            # what json.dumps writes in the style found: the input itself, except a raw DEL in an ASCII
            # file, which detect_style takes for ensure_ascii (as before orjson)
            assert out.read_bytes() == _written(loaded, found, found["trailing_newline"]).encode(), (style, text)
            fast += jsonio._dumped_by_orjson(loaded, found) is not None
    assert fast > 100  # orjson did write some of them


def test_plain_files_go_through_orjson(tmp_path):
    doc = {
        "images": [{"id": 1, "file_name": "a/000001.jpg"}],
        "annotations": [{"id": 7, "keypoints": [10.5, 20.25, 2, 0, 0, 0], "bbox": [1.0, 2.0, 3.0, 4.0], "score": None}],
    }
    for style in STYLES[:2] + STYLES[3:5]:
        path = tmp_path / "a.json"
        path.write_text(_written(doc, style, trailing=True), encoding="utf-8")
        loaded, found = jsonio.load_json(path)
        assert jsonio._dumped_by_orjson(loaded, found) == _written(doc, style, trailing=False).encode()


def test_a_nan_put_in_after_reading_is_not_written_as_null(tmp_path):
    path = tmp_path / "a.json"
    path.write_text('{"keypoints":[1.5,2.5,2]}')
    doc, style = jsonio.load_json(path)
    doc["keypoints"][0] = float("nan")
    assert jsonio._dumped_by_orjson(doc, style) is None
    with pytest.raises(InputError, match="too large"):
        jsonio.dump_json(doc, tmp_path / "out.json", style)


@pytest.mark.parametrize(
    "text, why",
    [
        ('{"a": NaN}', "NaN is not a valid JSON number"),
        ('{"a": [1, 2}', "invalid JSON at line 1 column"),
        ('{"a": "\t"}', "invalid JSON"),
    ],
)
def test_what_orjson_refuses_json_explains(tmp_path, text, why):
    path = tmp_path / "a.json"
    path.write_text(text)
    with pytest.raises(InputError, match=why):
        jsonio.load_json(path)


def test_numbers_orjson_would_change_are_read_by_json(tmp_path):
    path = tmp_path / "a.json"
    path.write_text('{"id": 123456789012345678901234567890, "x": 1e999}')
    doc, style = jsonio.load_json(path)
    assert doc["id"] == 123456789012345678901234567890 and doc["x"] == float("inf")
    with pytest.raises(InputError, match="too large for a 64-bit float"):
        jsonio.dump_json(doc, tmp_path / "out.json", style)


@pytest.mark.parametrize("bom", [b"", b"\xef\xbb\xbf"])
def test_the_style_read_without_decoding_is_the_decoded_texts(tmp_path, bom):
    path = tmp_path / "a.json"
    for text in ['{"caf\u00e9": [1, 2]}\n', '{\n    "a": "\u2028\u00e9" \n}', '{"a":1}', "[\n\t1\n]"]:
        path.write_bytes(bom + text.encode())
        doc, style = jsonio.load_json(path)
        assert doc == json.loads(text) and "nulls" in style  # read by orjson
        assert {k: v for k, v in style.items() if k not in ("nulls", "booleans", "raw")} == jsonio.detect_style(text)


@pytest.mark.parametrize(
    "text, other",
    [
        (b'{"a":1e-6}', True),
        (b"[0.00001]", True),
        (b"[1e-05]", True),
        (b'{"d":"re-identified e-mail"}', False),
        (b'{"s":"e-"}', False),
        (b"e-5", False),
        (b"[1.5e+20,3]", False),
    ],
)
def test_the_other_notation_is_a_digit_before_e_minus(text, other):
    assert jsonio._other_notation(text) is other


def test_the_collector_is_paused_while_parsing_and_left_as_it_was(tmp_path, monkeypatch):
    import gc

    path = tmp_path / "a.json"
    path.write_text('{"a":[[1,2],[3]]}')
    seen = []
    real_loads = jsonio.orjson.loads
    monkeypatch.setattr(jsonio.orjson, "loads", lambda body: seen.append(gc.isenabled()) or real_loads(body))
    was = gc.isenabled()
    try:
        for enabled in (True, False):
            (gc.enable if enabled else gc.disable)()
            assert jsonio.load_json(path)[0] == {"a": [[1, 2], [3]]}
            assert gc.isenabled() is enabled
        with pytest.raises(ZeroDivisionError), jsonio.collector_paused():
            _ = 1 / 0
        assert gc.isenabled() is False  # disabled before: stays so
    finally:
        (gc.enable if was else gc.disable)()
    assert seen == [False, False]
