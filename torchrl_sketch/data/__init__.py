"""Quick, Draw! data: files -> :class:`Drawing` -> paper splits -> rasterised reference banks.

Modules: ``drawing`` (the in-memory type), ``formats`` (simplified / raw ndjson and sketch-rnn npz
readers), ``root`` (where the files are), ``splits`` (the paper's categories and key_id splits),
``references`` (rasterisation through :mod:`torchrl_sketch.canvas`), ``stats`` (Table 3 figures),
``download`` (fetch official files).
"""

from torchrl_sketch.data.drawing import Drawing
from torchrl_sketch.data.formats import (
    IterStats,
    MalformedDataWarning,
    drawing_to_stroke3,
    iter_drawings,
    save_npz,
    stroke3_to_drawing,
)
from torchrl_sketch.data.references import (
    PLACEMENTS,
    build_references,
    drawing_to_canvas,
    placed_references,
    rasterize,
    translate_references,
)
from torchrl_sketch.data.root import (
    UnknownCategoryError,
    available_categories,
    category_file,
    default_data_root,
    load_category,
    resolve_root,
)
from torchrl_sketch.data.splits import (
    DEFAULT_TEST_FRACTION,
    DEFAULT_TRAIN_SIZE,
    DEFAULT_VAL_FRACTION,
    PAPER_CATEGORIES,
    PAPER_TEST_CATEGORIES,
    PAPER_TRAIN_CATEGORIES,
    PAPER_TRAIN_SIZE,
    first_split_drawings,
    first_test_drawings,
    paper_train_drawings,
    split_drawings,
    split_of,
)
from torchrl_sketch.data.stats import category_stats, sketch_stats, stroke_length

__all__ = [
    "DEFAULT_TEST_FRACTION",
    "DEFAULT_TRAIN_SIZE",
    "DEFAULT_VAL_FRACTION",
    "PAPER_CATEGORIES",
    "PAPER_TEST_CATEGORIES",
    "PAPER_TRAIN_CATEGORIES",
    "PAPER_TRAIN_SIZE",
    "PLACEMENTS",
    "Drawing",
    "IterStats",
    "MalformedDataWarning",
    "UnknownCategoryError",
    "available_categories",
    "build_references",
    "category_file",
    "category_stats",
    "default_data_root",
    "drawing_to_canvas",
    "drawing_to_stroke3",
    "first_split_drawings",
    "first_test_drawings",
    "iter_drawings",
    "load_category",
    "paper_train_drawings",
    "placed_references",
    "rasterize",
    "resolve_root",
    "save_npz",
    "sketch_stats",
    "split_drawings",
    "split_of",
    "stroke3_to_drawing",
    "stroke_length",
    "translate_references",
]
