"""The Quick, Draw! data layer on the real development subset in ../shared/data/quickdraw."""

from __future__ import annotations

import itertools
import json
import math
import random
import warnings
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from torchrl_sketch import canvas
from torchrl_sketch.config import ConfigError, compose_config
from torchrl_sketch.data import (
    PAPER_CATEGORIES,
    PAPER_TEST_CATEGORIES,
    PAPER_TRAIN_CATEGORIES,
    PLACEMENTS,
    Drawing,
    IterStats,
    MalformedDataWarning,
    UnknownCategoryError,
    available_categories,
    build_references,
    category_stats,
    default_data_root,
    drawing_to_canvas,
    drawing_to_stroke3,
    first_test_drawings,
    iter_drawings,
    load_category,
    paper_train_drawings,
    placed_references,
    rasterize,
    resolve_root,
    save_npz,
    sketch_stats,
    split_drawings,
    split_of,
)

REPO_ROOT = Path(__file__).resolve().parents[1]


def real_lines(quickdraw_root: Path, category: str, count: int) -> list[str]:
    with (quickdraw_root / "simplified" / f"{category}.ndjson").open(encoding="utf-8") as lines:
        return [next(lines) for _ in range(count)]


# ------------------------------------------------------------------------------------------ formats
def test_simplified_file_parses_into_drawings(quickdraw_root):
    drawings = load_category(quickdraw_root, "book")
    assert len(drawings) == 399
    first = drawings[0]
    assert (first.category, first.key_id, first.recognized) == ("book", "5082632029208576", True)
    assert first.countrycode is None and first.timestamp is None and first.times is None
    assert len(first.strokes) == 7
    np.testing.assert_array_equal(first.strokes[2], [[128, 179], [207, 175], [255, 184]])
    assert all(s.dtype == np.float64 and s.shape[1] == 2 for d in drawings for s in d.strokes)
    assert all(0 <= np.concatenate(d.strokes).min() and np.concatenate(d.strokes).max() <= 255 for d in drawings)


def test_category_names_with_spaces_and_capitals_load(quickdraw_root):
    for category in ("wine bottle", "The Mona Lisa"):
        drawings = load_category(quickdraw_root, category, limit=3)
        assert [d.category for d in drawings] == [category] * 3


def test_raw_file_parses_with_times_and_metadata(quickdraw_root):
    drawings = load_category(quickdraw_root, "book", kind="raw")
    assert len(drawings) == 4
    first = drawings[0]
    assert (first.key_id, first.countrycode) == ("5248885012299776", "CA")
    assert first.timestamp.startswith("2017-01-30")
    assert first.strokes[0][0, 0] == 701
    assert np.concatenate(first.strokes).max() > 255
    assert len(first.times) == len(first.strokes)
    for stroke, times in zip(first.strokes, first.times):
        assert len(times) == len(stroke)
        assert np.all(np.diff(times) >= 0)


def test_npz_stroke3_round_trip(quickdraw_root, tmp_path):
    train = load_category(quickdraw_root, "whale", limit=5)
    test = load_category(quickdraw_root, "sun", limit=3)
    rows = drawing_to_stroke3(train[0])
    assert rows.dtype == np.int16 and rows.shape == (train[0].num_points, 3)
    assert rows[:, 2].sum() == len(train[0].strokes) and rows[-1, 2] == 1
    path = tmp_path / "whale.npz"
    save_npz(path, {"train": train, "valid": [], "test": test})
    with np.load(path, allow_pickle=True) as archive:
        assert sorted(archive.files) == ["test", "train", "valid"]
        assert archive["train"].dtype == object and archive["train"][0].dtype == np.int16
    for split, originals in (("train", train), ("test", test)):
        stats = IterStats()
        loaded = list(iter_drawings(path, split=split, stats=stats))
        assert stats.valid == len(originals)
        for original, copy in zip(originals, loaded, strict=True):
            assert copy.category == "whale" and copy.key_id.startswith(f"whale/{split}/")
            assert len(copy.strokes) == len(original.strokes)
            for a, b in zip(original.strokes, copy.strokes):
                np.testing.assert_array_equal(a, b)
    with pytest.raises(ValueError, match="no split 'validation'"):
        next(iter_drawings(path, split="validation"))


def test_npz_bad_and_empty_entries_are_skipped_and_counted(quickdraw_root, tmp_path):
    good = [drawing_to_stroke3(d) for d in load_category(quickdraw_root, "dog", limit=2)]
    entries = np.empty(4, dtype=object)
    entries[:] = [good[0], np.zeros((3, 2), np.int16), np.zeros((0, 3), np.int16), good[1]]
    path = tmp_path / "dog.npz"
    np.savez(path, train=entries)
    stats = IterStats()
    with pytest.warns(MalformedDataWarning, match=r"dog\.npz.*train entry\(s\): 1 \(expected a numeric \[n, 3\]"):
        drawings = list(iter_drawings(path, stats=stats))
    assert len(drawings) == 2 and stats.malformed[0][0] == 1 and stats.empty == [2]


# ---------------------------------------------------------------------------------------- streaming
def test_iter_drawings_stops_after_limit_without_reading_further(quickdraw_root, tmp_path):
    lines = real_lines(quickdraw_root, "fan", 20)
    out_of_range = json.loads(lines[9])
    out_of_range["drawing"][0][0][0] = 999
    lines[9] = json.dumps(out_of_range) + "\n"
    path = tmp_path / "fan.ndjson"
    path.write_text("".join(lines), encoding="utf-8")

    stats = IterStats()
    taken = list(iter_drawings(path, limit=5, stats=stats))
    assert [d.key_id for d in taken] == [json.loads(line)["key_id"] for line in lines[:5]]
    assert stats.records_read == 5
    with pytest.raises(ValueError):
        list(iter_drawings(path, limit=15))


def test_iter_drawings_is_lazy(quickdraw_root):
    stats = IterStats()
    stream = iter_drawings(quickdraw_root / "simplified" / "dog.ndjson", stats=stats)
    next(stream)
    next(stream)
    assert stats.records_read == 2
    stream.close()


# ---------------------------------------------------------------------------------------- bad input
def test_malformed_and_empty_lines_are_skipped_counted_and_reported(quickdraw_root, tmp_path):
    good = real_lines(quickdraw_root, "chair", 4)
    mismatch = json.loads(good[0])
    mismatch["drawing"][0][1] = mismatch["drawing"][0][1][:-1]
    no_times = json.loads(good[1])
    no_times["drawing"] = {"strokes": no_times["drawing"]}
    lines = [
        good[0],
        '{"word": "chair", "key_id": "1", "drawing": [[[1, 2], [3, 4]]\n',
        good[1],
        json.dumps({"word": "chair", "key_id": "2"}) + "\n",
        json.dumps(mismatch) + "\n",
        good[2],
        json.dumps(no_times) + "\n",
        json.dumps({"word": "chair", "key_id": "3", "drawing": []}) + "\n",
        json.dumps({"word": "chair", "key_id": "4", "drawing": [[[1, 2]]]}) + "\n",
        good[3],
    ]
    path = tmp_path / "chair.ndjson"
    path.write_text("".join(lines), encoding="utf-8")
    stats = IterStats()
    with pytest.warns(MalformedDataWarning) as caught:
        drawings = list(iter_drawings(path, stats=stats))
    assert [d.key_id for d in drawings] == [json.loads(line)["key_id"] for line in good]
    assert stats.num_malformed == 5 and stats.num_empty == 1 and stats.valid == 4
    assert [line for line, _ in stats.malformed] == [2, 4, 5, 7, 9]
    assert stats.empty == [8]
    reasons = dict(stats.malformed)
    assert "bad JSON" in reasons[2] and "missing 'drawing'" in reasons[4] and "lengths" in reasons[5]
    message = str(caught[0].message)
    assert str(path) in message
    for line in ("2 (", "4 (", "5 (", "7 (", "9 (", "line(s) 8"):
        assert line in message


def test_out_of_range_coordinates_name_the_drawing(quickdraw_root, tmp_path):
    lines = real_lines(quickdraw_root, "bus", 3)
    record = json.loads(lines[2])
    record["drawing"][0][1][0] = 256
    lines[2] = json.dumps(record) + "\n"
    path = tmp_path / "bus.ndjson"
    path.write_text("".join(lines), encoding="utf-8")
    with pytest.raises(ValueError, match=rf"key_id={record['key_id']}.*bus.ndjson, line 3.*0\.\.255"):
        list(iter_drawings(path))


def test_unknown_category_lists_the_available_ones(quickdraw_root):
    with pytest.raises(UnknownCategoryError) as error:
        load_category(quickdraw_root, "unicorn hammer")
    message = str(error.value)
    assert "unicorn hammer" in message
    assert "available (345)" in message and "wine bottle" in message and "The Mona Lisa" in message
    with pytest.raises(UnknownCategoryError, match="Book"):
        load_category(quickdraw_root, "Book")


def test_optional_fields_may_be_absent(quickdraw_root, tmp_path):
    record = json.loads(real_lines(quickdraw_root, "sun", 1)[0])
    del record["recognized"], record["word"]
    path = tmp_path / "sun.ndjson"
    path.write_text(json.dumps(record) + "\n", encoding="utf-8")
    (drawing,) = iter_drawings(path)
    assert drawing.category == "sun" and drawing.recognized is None


# ---------------------------------------------------------------------------------------- data root
def test_official_flat_layout_is_found(quickdraw_root, tmp_path):
    (tmp_path / "hammer.ndjson").write_text("".join(real_lines(quickdraw_root, "hammer", 6)), encoding="utf-8")
    assert available_categories(tmp_path) == ["hammer"]
    assert [d.key_id for d in load_category(tmp_path, "hammer")] == [
        d.key_id for d in load_category(quickdraw_root, "hammer", limit=6)
    ]


def test_default_root_does_not_depend_on_the_working_directory(tmp_path, monkeypatch):
    monkeypatch.delenv("QUICKDRAW_ROOT", raising=False)
    from_repo = default_data_root()
    assert (from_repo / "simplified").is_dir()  # ../shared/data/quickdraw, or the packaged sample without it
    monkeypatch.chdir(tmp_path)
    assert default_data_root() == from_repo
    assert resolve_root(None) == from_repo
    monkeypatch.setenv("QUICKDRAW_ROOT", str(tmp_path))
    assert default_data_root() == tmp_path.resolve()
    with pytest.raises(FileNotFoundError, match="does-not-exist"):
        resolve_root(tmp_path / "does-not-exist")


def test_config_composes_and_its_root_loads(monkeypatch):
    monkeypatch.delenv("QUICKDRAW_ROOT", raising=False)
    cfg = compose_config("train")
    assert tuple(cfg.data.train_categories) == PAPER_TRAIN_CATEGORIES
    assert tuple(cfg.data.test_categories) == PAPER_TEST_CATEGORIES
    assert (cfg.data.train_size, cfg.data.test_fraction, cfg.data.val_fraction) == (2800, 0.05, 0.05)
    assert cfg.data.canvas_size == canvas.CANVAS_SIZE
    root = resolve_root(cfg.data.root)
    assert root == default_data_root() and set(PAPER_CATEGORIES) <= set(available_categories(root))


def test_loading_never_writes_into_the_data_root(quickdraw_root):
    def snapshot():
        return sorted((str(p.relative_to(quickdraw_root)), p.stat().st_mtime_ns) for p in quickdraw_root.rglob("*"))

    before = snapshot()
    for category in PAPER_CATEGORIES:
        load_category(quickdraw_root, category, limit=5)
        load_category(quickdraw_root, category, kind="raw")
    paper_train_drawings(quickdraw_root, train_size=16)
    assert snapshot() == before


# ------------------------------------------------------------------------------------------- splits
def test_split_is_deterministic_disjoint_and_order_free(quickdraw_root):
    drawings = load_category(quickdraw_root, "flower")
    train, test = split_drawings(drawings, "train"), split_drawings(drawings, "test")
    train_ids, test_ids = {d.key_id for d in train}, {d.key_id for d in test}
    assert not train_ids & test_ids
    assert train_ids | test_ids == {d.key_id for d in drawings}
    assert 0.02 < len(test) / len(drawings) < 0.09
    shuffled = drawings[:]
    random.Random(1).shuffle(shuffled)
    assert {d.key_id for d in split_drawings(shuffled, "test")} == test_ids
    assert 0.14 < len(split_drawings(drawings, "test", test_fraction=0.2)) / len(drawings) < 0.26
    assert {d.key_id for d in split_drawings(drawings, "test", test_fraction=0.5)} > test_ids
    assert split_of("5082632029208576") == split_of("5082632029208576")
    with pytest.raises(ValueError, match="split must be one of"):
        split_drawings(drawings, "valid")


def test_paper_train_set_is_balanced_seeded_and_from_the_train_split(quickdraw_root):
    first = paper_train_drawings(quickdraw_root, train_size=83, seed=3)
    again = paper_train_drawings(quickdraw_root, train_size=83, seed=3)
    other = paper_train_drawings(quickdraw_root, train_size=83, seed=4)
    assert [d.key_id for d in first] == [d.key_id for d in again]
    assert {d.key_id for d in first} != {d.key_id for d in other}
    counts = [sum(d.category == c for d in first) for c in PAPER_TRAIN_CATEGORIES]
    assert counts == [11, 11, 11, 10, 10, 10, 10, 10]
    assert len({d.key_id for d in first}) == 83
    assert all(split_of(d.key_id) == "train" for d in first)


def test_paper_train_set_fills_a_short_category_from_the_others(quickdraw_root):
    drawings = paper_train_drawings(quickdraw_root, train_size=3000)
    counts = {c: sum(d.category == c for d in drawings) for c in PAPER_TRAIN_CATEGORIES}
    whale_train = len(split_drawings(load_category(quickdraw_root, "whale"), "train"))
    assert len(drawings) == 3000 and len({d.key_id for d in drawings}) == 3000
    assert whale_train < 375 and counts["whale"] == whale_train
    assert all(375 <= n <= 376 for c, n in counts.items() if c != "whale")


def test_paper_train_set_larger_than_the_data_is_an_error(quickdraw_root):
    with pytest.raises(ValueError, match=r"train_size=3000 needs 3000 train drawings, but .* hold \d+ \(book: \d+"):
        paper_train_drawings(quickdraw_root, train_size=3000, test_fraction=0.2)


def test_evaluation_sketches_are_the_first_of_each_test_split(quickdraw_root):
    chosen = first_test_drawings(quickdraw_root, PAPER_CATEGORIES, 6)
    assert [d.category for d in chosen] == [c for c in PAPER_CATEGORIES for _ in range(6)]
    assert all(split_of(d.key_id) == "test" for d in chosen)
    fewer = first_test_drawings(quickdraw_root, PAPER_CATEGORIES, 2)
    assert [d.key_id for d in fewer] == [d.key_id for i, d in enumerate(chosen) if i % 6 < 2], "a smaller set is a subset"
    with pytest.raises(ValueError, match="'book' has no test-split drawing among the 3 read"):
        first_test_drawings(quickdraw_root, ["book"], 1, limit_per_category=3)


# ------------------------------------------------------------------------------------ rasterisation
def test_real_drawing_rasterises_inside_the_margin_with_its_aspect_ratio(quickdraw_root):
    drawing = load_category(quickdraw_root, "wine bottle", limit=1)[0]
    points = np.concatenate(drawing.strokes)
    source_w, source_h = points.max(axis=0) - points.min(axis=0)
    assert source_h > 1.5 * source_w
    image = rasterize(drawing)
    assert image.shape == (canvas.CANVAS_SIZE, canvas.CANVAS_SIZE) and image.dtype == np.uint8
    assert set(np.unique(image)) == {0, 1}

    fitted = np.concatenate(drawing_to_canvas(drawing))
    ys, xs = np.nonzero(image)
    offsets, valid = canvas.stamp_table()
    dot = offsets[int(canvas.encode_action(0, 0, 0))][valid[int(canvas.encode_action(0, 0, 0))]]
    pen = int(-dot.min()), int(dot.max())  # how far the line model inks around a point
    assert (xs.min(), xs.max(), ys.min(), ys.max()) == (
        fitted[:, 0].min() - pen[0], fitted[:, 0].max() + pen[1], fitted[:, 1].min() - pen[0], fitted[:, 1].max() + pen[1]
    )
    ys, xs = fitted[:, 1], fitted[:, 0]
    margin, last = canvas.CANVAS_MARGIN, canvas.CANVAS_SIZE - 1
    assert (ys.min(), ys.max()) == (margin, last - margin)
    assert xs.min() >= margin and xs.max() <= last - margin
    scale = (last - 2 * margin) / source_h
    assert abs((xs.max() - xs.min()) - source_w * scale) <= 1.0
    assert abs((xs.min() + xs.max()) / 2 - last / 2) <= 1.0
    assert all(image[y, x] == 1 for x, y in fitted)


def test_build_references_matches_rasterize(quickdraw_root):
    categories = ["triangle", "bus", "The Mona Lisa"]
    drawings = [d for c in categories for d in load_category(quickdraw_root, c, limit=4)]
    references = build_references(drawings, categories)
    assert references.batch_size == torch.Size([12])
    assert references["reference"].dtype == torch.uint8
    assert references["reference"].shape == (12, canvas.packed_size())
    assert references["start"].dtype == torch.int64 and references["start"].shape == (12, 2)
    assert references["category"].dtype == torch.int64
    assert references["category"].tolist() == [0] * 4 + [1] * 4 + [2] * 4
    images = canvas.unpack_canvas(references["reference"])
    for image, start, drawing in zip(images, references["start"], drawings):
        torch.testing.assert_close(image, torch.from_numpy(rasterize(drawing)))
        assert start.tolist() == drawing_to_canvas(drawing)[0][0].tolist()
        assert image[start[1], start[0]] == 1
    with pytest.raises(ValueError, match="'The Mona Lisa', not one of"):
        build_references(drawings, ["triangle", "bus"])


# -------------------------------------------------------------------------------------------- stats
def test_sketch_stats_of_a_real_five_point_triangle(quickdraw_root):
    drawing = load_category(quickdraw_root, "triangle")[193]
    assert drawing.key_id == "4516083509755904"
    np.testing.assert_array_equal(drawing.strokes[0], [[8, 255], [0, 216], [6, 166], [30, 89], [69, 0]])
    length = math.hypot(8, 39) + math.hypot(6, 50) + math.hypot(24, 77) + math.hypot(39, 89)
    stats = sketch_stats(drawing)
    assert stats["strokes"] == 1 and stats["points"] == 5
    assert stats["velocity"] == pytest.approx(length / 5)


def test_category_stats_average_per_sketch_figures():
    dot_and_line = Drawing([np.array([[0.0, 0.0], [3.0, 4.0]]), np.array([[10.0, 10.0]])], "x", "a")
    square = Drawing([np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0], [0.0, 0.0]])], "x", "b")
    assert sketch_stats(dot_and_line) == {"strokes": 2, "points": 3, "velocity": pytest.approx(5 / 3)}
    assert sketch_stats(square)["velocity"] == pytest.approx(8 / 5)
    assert category_stats([dot_and_line, square]) == {
        "drawings": 2,
        "strokes": 1.5,
        "points": 4.0,
        "velocity": pytest.approx((5 / 3 + 8 / 5) / 2),
    }
    with pytest.raises(ValueError):
        category_stats([])


def test_loading_the_paper_categories_emits_no_warnings(quickdraw_root):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        drawings = [d for c in PAPER_CATEGORIES for d in load_category(quickdraw_root, c, limit=400)]
    assert len(drawings) == 13 * 400 - 1


def test_validation_split_sits_apart_from_test_and_train(quickdraw_root):
    drawings = load_category(quickdraw_root, "flower")
    splits = {name: {d.key_id for d in split_drawings(drawings, name, 0.05, 0.05)} for name in ("train", "validation", "test")}
    assert not (splits["train"] & splits["validation"] or splits["train"] & splits["test"] or splits["validation"] & splits["test"])
    assert set().union(*splits.values()) == {d.key_id for d in drawings}
    assert 0.02 < len(splits["validation"]) / len(drawings) < 0.09
    assert splits["test"] == {d.key_id for d in split_drawings(drawings, "test")}, "validation leaves test alone"
    wider = {d.key_id for d in split_drawings(drawings, "validation", 0.2, 0.05)}
    assert wider == splits["validation"], "a larger test split moves train drawings only"
    with pytest.raises(ValueError, match="val_fraction"):
        split_of("5082632029208576", 0.6, 0.5)


def test_a_composed_configs_train_validation_and_test_drawings_are_disjoint(quickdraw_root):
    from torchrl_sketch.evaluation.report import evaluation_sketches
    from torchrl_sketch.training.common import training_references, validation_drawings

    cfg = compose_config("train", ["+experiment=shipped", f"data.root={quickdraw_root}"])
    _, _, train = training_references(cfg)
    validation = validation_drawings(cfg, int(cfg.dqn.eval.sketches_per_category))
    test, _ = evaluation_sketches(cfg, [*cfg.data.train_categories, *cfg.data.test_categories])
    assert len(train) == cfg.data.train_size and len(test) > 13 * 15 and len(validation) > 13 * 10
    ids = {name: {d.key_id for d in drawings} for name, drawings in
           (("train", train), ("validation", validation), ("test", test))}
    assert not (ids["train"] & ids["validation"] or ids["train"] & ids["test"] or ids["validation"] & ids["test"])
    assert all(split_of(k, cfg.data.test_fraction, cfg.data.val_fraction) == "validation" for k in ids["validation"])


def test_a_multi_placement_evaluation_scores_each_validation_sketch_at_each_placement(quickdraw_root):
    """``dqn.eval.placements=N`` evaluates every validation sketch at the first N placements within one
    pixel, placement after placement: block k is block 0 moved by ``PLACEMENTS``' k-th offset, pen start
    and ink together."""
    from torchrl_sketch.training.common import evaluation_references

    cfg = compose_config("train", ["+experiment=smoke", f"data.root={quickdraw_root}"])
    once = evaluation_references(cfg, 2)
    placed = evaluation_references(cfg, 2, 5)
    assert len(placed) == 5 * len(once) and len(once) == 2 * 13
    for block, (dx, dy) in enumerate(list(PLACEMENTS.values())[:5]):
        copy = placed[block * len(once):(block + 1) * len(once)]
        assert torch.equal(copy["start"], once["start"] + torch.tensor([dx, dy]))
        assert torch.equal(copy["reference"], canvas.translate_packed(once["reference"], dx, dy))
        assert torch.equal(copy["category"], once["category"])
    assert list(PLACEMENTS)[:5] == ["unmoved", "right", "left", "down", "up"] and len(PLACEMENTS) == 9
    assert len(set(PLACEMENTS.values())) == 9 and all(max(map(abs, shift)) <= 1 for shift in PLACEMENTS.values())
    with pytest.raises(ValueError, match=r"placements=10: expected 1 to 9"):
        placed_references(once, 10)
    with pytest.raises(ConfigError) as error:
        compose_config("train", ["dqn.eval.placements=0", "pretrain.eval.placements=3", "data.margin=0"])
    assert "dqn.eval.placements=0: expected 1 to 9 placements within one pixel" in str(error.value)
    assert "pretrain.eval.placements=3 with data.margin=0: a sketch moved one pixel would lose" in str(error.value)


def test_references_are_opencv_lines_through_the_patch_sized_moves(quickdraw_root):
    """The stamped rasteriser inks what ``cv2.line`` inks along every patch-sized move, on real sketches."""
    for category in ("cat", "sun", "The Mona Lisa", "squiggle"):
        for drawing in load_category(quickdraw_root, category, limit=30):
            expected = np.zeros((canvas.CANVAS_SIZE, canvas.CANVAS_SIZE), np.uint8)
            for stroke in drawing_to_canvas(drawing):
                dense = [tuple(stroke[0])]
                for start, end in itertools.pairwise(stroke):
                    dense += canvas.split_segment(start, end)[1:]
                for start, end in zip(dense, dense[1:] or dense):  # a one-point stroke is a dot
                    cv2.line(expected, tuple(map(int, start)), tuple(map(int, end)), 1, canvas.LINE_THICKNESS, cv2.LINE_8)
            assert np.array_equal(rasterize(drawing), expected), drawing.key_id
