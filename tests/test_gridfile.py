"""grid.json: layout, round trip and validation (issue 3)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from hitme.errors import InputError
from hitme.gridfile import GridSpec, GridTag, get_family, load_grid, save_grid
from hitme.gridlayout import layout_grid, upright_square


def _doc(tags, size_m=1.0, cells=10, family="tag36h11"):
    return {"family": family, "size_m": size_m, "cells": cells, "tags": tags}


def _write(tmp_path, doc, name="grid.json"):
    path = tmp_path / name
    path.write_text(json.dumps(doc))
    return path


def _tag(tag_id, centre, side=0.1):
    return {"id": tag_id, "corners_m": upright_square(centre, side).tolist()}


def test_layout_paper_grid_places_tags_on_vertices_and_skips_origin():
    spec = layout_grid(4.0, 40, tag_size_m=0.12, tag_every=5)
    ids, corners = spec.tag_corners_m()
    assert len(ids) == 9 * 9 - 1
    assert ids.tolist() == list(range(80))
    centres = corners.mean(axis=1)
    # interior vertices: the tag is centred on the vertex
    interior = (centres > 0.2).all(axis=1) & (centres < 3.8).all(axis=1)
    assert interior.sum() == 7 * 7
    np.testing.assert_allclose(centres[interior] / 0.5, np.round(centres[interior] / 0.5), atol=1e-12)
    # no tag covers the robot's vertex, and nothing lies within the quiet zone of the edge
    quiet = 2 * 0.12 / 8
    assert corners.min() == pytest.approx(quiet)
    assert corners.max() == pytest.approx(4.0 - quiet)
    assert not any(np.allclose(c.mean(axis=0), [0.09, 0.09]) for c in corners)
    # TL, TR, BR, BL seen from above with y up: TL has the smallest x and the largest y
    tl, tr, br, bl = corners[0]
    assert tl[0] < tr[0] and tl[1] > bl[1] and br[0] > bl[0] and tr[1] > br[1]


def test_layout_origin_tag_on_request():
    spec = layout_grid(4.0, 40, origin_tag=True)
    assert len(spec.tags) == 81
    np.testing.assert_allclose(spec.tags[0].centre_m, [0.09, 0.09])


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"tag_size_m": 0.12, "tag_every": 1}, "do not fit at a spacing"),
        ({"tag_size_m": 0.45, "tag_every": 5}, "do not fit at a spacing"),
        ({"tag_size_m": 5.0}, "larger than the"),
        ({"family": "tag99h1"}, "unknown tag family"),
        ({"tag_every": 1, "tag_size_m": 0.02, "family": "tag16h5"}, "has only 30 ids"),
    ],
)
def test_layout_rejects_impossible_layouts(kwargs, message):
    with pytest.raises(ValueError, match=message):
        layout_grid(4.0, 40, **kwargs)


def test_round_trip_keeps_corners_and_extra_keys(tmp_path):
    spec = layout_grid(2.0, 20, tag_size_m=0.1, tag_every=4, family="tag25h9")
    spec = GridSpec(spec.family, spec.size_m, spec.cells, spec.tags, {**spec.extra, "lab": "B12"})
    path = tmp_path / "grid.json"
    save_grid(path, spec)
    back = load_grid(path)
    assert back.family == "tag25h9" and back.size_m == 2.0 and back.cells == 20
    ids0, c0 = spec.tag_corners_m()
    ids1, c1 = back.tag_corners_m()
    assert ids0.tolist() == ids1.tolist()
    np.testing.assert_array_equal(c0, c1)
    assert back.extra["lab"] == "B12" and back.extra["tag_every"] == 4
    assert not list(tmp_path.glob(".*tmp"))  # the atomic write left no temporary file


def test_save_refuses_an_invalid_grid_and_writes_nothing(tmp_path):
    bad = GridSpec("tag36h11", 1.0, 10, (GridTag(0, upright_square([2.0, 0.5], 0.1)),))
    path = tmp_path / "grid.json"
    with pytest.raises(InputError, match="outside the play area"):
        save_grid(path, bad)
    assert not path.exists()


@pytest.mark.parametrize(
    ("tags", "message"),
    [
        ([_tag(3, [0.3, 0.3]), _tag(3, [0.7, 0.7])], "duplicate tag id 3"),
        ([_tag(1, [2.5, 0.5])], "tag 1: corner .* 1.55 m outside the play area"),
        ([_tag(1, [30.0, 40.0], side=12.0)], "tag 1: sides of 12 m .* look like centimetres"),
        ([_tag(1, [300.0, 400.0], side=200.0)], "tag 1: sides of 200 m .* look like millimetres"),
        (
            [{"id": 2, "corners_m": [[0.1, 0.3], [0.3, 0.3], [0.3, 0.1], [0.1, 0.15]]}],
            "tag 2 is not a square",
        ),
        (
            [{"id": 2, "corners_m": [[0.1, 0.1], [0.3, 0.1], [0.3, 0.3], [0.1, 0.3]]}],
            "counter-clockwise",
        ),
        ([_tag(4, [0.3, 0.3]), _tag(5, [0.35, 0.32])], "tags 4 and 5 overlap"),
        ([_tag(600, [0.3, 0.3])], "outside tag36h11's ids"),
        ([{"id": 1, "corners_m": [[0, 0], [1, 1]]}], "four \\[x, y\\] pairs"),
        ([{"id": "a", "corners_m": []}], "id must be a whole number"),
    ],
)
def test_load_rejects_bad_tags_with_one_line_naming_the_file(tmp_path, tags, message):
    path = _write(tmp_path, _doc(tags))
    with pytest.raises(InputError, match=message) as info:
        load_grid(path)
    text = str(info.value)
    assert text.startswith(str(path)) and "\n" not in text


def test_rotated_tags_that_touch_are_not_an_overlap(tmp_path):
    # a tag rotated by 45 degrees next to an upright one, sharing no interior
    c = np.array([0.5, 0.5])
    r = 0.05 * np.sqrt(2)
    diamond = [[c[0] - r, c[1]], [c[0], c[1] + r], [c[0] + r, c[1]], [c[0], c[1] - r]]
    upright = upright_square([0.5 + r + 0.05, 0.5], 0.1)
    load_grid(_write(tmp_path, _doc([{"id": 0, "corners_m": diamond}, _tag(1, upright.mean(0))])))
    shifted = upright_square([0.5 + r + 0.04, 0.5], 0.1)
    with pytest.raises(InputError, match="overlap"):
        load_grid(
            _write(tmp_path, _doc([{"id": 0, "corners_m": diamond}, _tag(1, shifted.mean(0))]))
        )


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("{not json", "not valid JSON"),
        ("[]", "must hold a JSON object"),
        (json.dumps({"family": "tag36h11", "cells": 4, "tags": []}), "missing key.*size_m"),
        (json.dumps(_doc([], size_m=-1)), "size_m must be a number > 0"),
        (json.dumps(_doc([], size_m="4")), "size_m must be a number"),
        (json.dumps(_doc([], cells=2.5)), "cells must be a whole number"),
        (json.dumps(_doc([], family="tagXYZ")), "unknown tag family"),
    ],
)
def test_load_rejects_bad_documents(tmp_path, text, message):
    path = tmp_path / "grid.json"
    path.write_text(text)
    with pytest.raises(InputError, match=message):
        load_grid(path)


def test_load_missing_file(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        load_grid(tmp_path / "nope.json")


def test_family_table_matches_opencv():
    import cv2

    for name, dictionary in [
        ("tag36h11", cv2.aruco.DICT_APRILTAG_36h11),
        ("tag25h9", cv2.aruco.DICT_APRILTAG_25h9),
        ("tag16h5", cv2.aruco.DICT_APRILTAG_16h5),
    ]:
        d = cv2.aruco.getPredefinedDictionary(dictionary)
        assert get_family(name).data_bits == d.markerSize
        assert get_family(name).codes == d.bytesList.shape[0]


def test_tags_around_the_play_area_are_accepted(tmp_path):
    # a border of tags outside [0, L]^2 (the ball never lands on one), partly and wholly out
    tags = [_tag(0, [-0.06, 0.56]), _tag(1, [1.1, 0.5]), _tag(2, [0.5, -0.3]), _tag(3, [0.5, 0.5])]
    spec = load_grid(_write(tmp_path, _doc(tags)))
    assert [t.id for t in spec.tags] == [0, 1, 2, 3]
    np.testing.assert_allclose(spec.tag(0).centre_m, [-0.06, 0.56])


@pytest.mark.parametrize(
    ("size_m", "message"),
    [
        (3000.0, "size_m 3000 looks like millimetres \\(a 3 m grid\\)"),
        (400.0, "size_m 400 looks like centimetres \\(a 4 m grid\\)"),
    ],
)
def test_a_grid_in_mm_or_cm_is_refused_in_one_line(tmp_path, size_m, message):
    path = _write(tmp_path, _doc([], size_m=size_m))
    with pytest.raises(InputError, match=message) as info:
        load_grid(path)
    assert "\n" not in str(info.value)


# --- through the console scripts (issue 15: tags anywhere; issue 16 item 12: units) -------

SAMPLE_GRID = Path(__file__).resolve().parents[1] / "data" / "sample" / "grid.json"


def _sample_doc():
    return json.loads(SAMPLE_GRID.read_text())


def _scaled(factor):
    doc = _sample_doc()
    doc["size_m"] *= factor
    for t in doc["tags"]:
        t["corners_m"] = [[factor * x, factor * y] for x, y in t["corners_m"]]
    return doc


def _edited(edit):
    doc = _sample_doc()
    edit(doc["tags"])
    return doc


def _set(tags, k, key, value):
    tags[k][key] = value


BAD_GRIDS = {
    "millimetres": (lambda: _scaled(1000.0), "looks like millimetres"),
    "centimetres": (lambda: _scaled(100.0), "looks like centimetres"),
    "overlap": (lambda: _edited(lambda t: _set(t, 1, "corners_m", t[0]["corners_m"])),
                "tags 0 and 1 overlap"),
    "not square": (lambda: _edited(lambda t: t[2]["corners_m"][0].__setitem__(0, 0.0)),
                   "tag 2 is not a square"),
    "mirrored": (lambda: _edited(lambda t: _set(t, 3, "corners_m", t[3]["corners_m"][::-1])),
                 "tag 3: corners run counter-clockwise"),
    "id out of range": (lambda: _edited(lambda t: _set(t, 4, "id", 600)),
                        "id 600 is outside tag36h11's ids"),
    "duplicate id": (lambda: _edited(lambda t: _set(t, 5, "id", 0)), "duplicate tag id 0"),
}


@pytest.mark.parametrize("case", sorted(BAD_GRIDS))
def test_grid_check_and_annotate_refuse_a_bad_grid_in_one_line(tmp_path, capsys, case):
    from clitools import assert_refused, invoke, snapshot

    make, message = BAD_GRIDS[case]
    grid = _write(tmp_path, make())
    before = snapshot(tmp_path)
    assert_refused(invoke("grid", ["check", grid], capsys), str(grid), message,
                   before=before, folders=(tmp_path,))
    result = invoke("annotate", ["bounces", SAMPLE_GRID.parent / "overhead.mp4", "--grid", grid,
                                 "-o", tmp_path / "bounces.csv"], capsys)
    assert_refused(result, str(grid), message, before=before, folders=(tmp_path,))


def test_grid_check_accepts_a_border_of_tags_outside_the_play_area(tmp_path, capsys):
    from clitools import assert_schema, invoke

    doc = _sample_doc()
    # a row of tags below y = 0 and one left of x = 0, as a lab lays a border around the floor
    doc["tags"] += [_tag(100 + k, [0.5 + 0.5 * k, -0.15], 0.2) for k in range(4)]
    doc["tags"].append(_tag(104, [-0.15, 1.0], 0.2))
    result = invoke("grid", ["check", _write(tmp_path, doc), "--json"], capsys)
    assert result.code == 0, result.err
    s = json.loads(result.out)
    assert_schema("grid-check", s)
    assert s["tags"] == 53 and s["tags_inside_play_area"] == 48
    assert s["tags_outside_play_area"] == [100, 101, 102, 103, 104]
    assert s["tags_extent_m"][0] == pytest.approx([-0.25, -0.25])


# --- grid.json's corner order against the detected tags (issue 16 item 8) --------------


def _seen_from_a_tilted_camera(floor):
    from hitme.camera import CameraModel

    cam = CameraModel(np.array([[600.0, 0, 320], [0, 600, 240], [0, 0, 1]]),
                      np.array([-0.25, 0.05, 0, 0, 0]), 640, 480,
                      np.array([3.0, 0.2, 0.1]), np.array([-1.5, 1.4, 4.0]))
    pts = np.c_[floor.reshape(-1, 2), np.zeros(floor.size // 2)]
    return cam.project(pts).reshape(floor.shape)


def test_corners_late_names_each_misordered_tag_through_a_distorting_lens():
    from hitme.tag_orientation import corners_late

    spec = layout_grid(3.0, 30, tag_size_m=0.2, tag_every=5)
    ids, floor = spec.tag_corners_m()
    image = _seen_from_a_tilted_camera(floor)
    assert corners_late(floor, image).tolist() == [0] * len(ids)
    bad = floor.copy()
    bad[3] = np.roll(floor[3], -1, axis=0)   # one corner late
    bad[7] = np.roll(floor[7], 1, axis=0)    # one early
    bad[9] = np.roll(floor[9], 2, axis=0)    # a half turn
    late = corners_late(bad, image)
    assert {int(i): int(k) for i, k in zip(ids, late, strict=True) if k} == {3: 1, 7: 3, 9: 2}


def test_annotate_refuses_a_grid_whose_corners_start_one_corner_late(tmp_path, capsys):
    """On main: exit 0, residual 0.04 px, every floor point 0.200 m off."""
    from clitools import assert_refused, invoke, snapshot

    doc = _sample_doc()
    for t in doc["tags"]:
        t["corners_m"] = t["corners_m"][1:] + t["corners_m"][:1]
    grid = _write(tmp_path, doc)
    before = snapshot(tmp_path)
    result = invoke("annotate", ["bounces", SAMPLE_GRID.parent / "overhead.mp4", "--grid", grid,
                                 "--camera", SAMPLE_GRID.parent / "overhead_camera.yaml",
                                 "-o", tmp_path / "bounces.csv"], capsys)
    assert_refused(result, str(grid), "tag(s) 0, 1, 2, 3, 4, 5, 6, 7 and 40 more (48 of 48 seen)",
                   "start one corner late", before=before, folders=(tmp_path,))
