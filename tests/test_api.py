"""The public API and the house: pinned names, modules that import alone, the README's
quick start as written, one mask loader."""

import ast
import importlib
import os
import pydoc
import re
import sys

import numpy as np
import pytest
from PIL import Image

import fit
import model
from tests.helpers import REPO

FIT_API = [
    "HairfitError",
    "load_frame",
    "Frame",
    "extract_lock",
    "Target",
    "segment_hairstyle",
    "Hairstyle2D",
    "Region",
    "fit_frames",
    "FitFrames",
    "fit_hairstyle",
    "FitHairstyle",
    "FrameReport",
    "SolveSettings",
    "Stage",
    "score",
    "render",
    "preview",
    "export",
    "load_keyframes",
    "save_keyframes",
    "KeyframeFile",
    "Bundle",
    "Keyframe",
    "Camera",
    "Head",
    "read_mask",
    "save_mask",
]
MODEL_API = [
    "AbstractCamera",
    "Chord",
    "OrthographicCamera",
    "PerspectiveCamera",
    "Pose",
    "Shape",
    "SilhouetteResult",
    "SilhouetteSettings",
    "Topology",
    "basis",
    "basis_derivative",
    "build_mesh",
    "check_pose",
    "child_slices",
    "evaluate",
    "evaluate_derivative",
    "from_matrix",
    "guide_frames",
    "interpolate_pose",
    "mesh_faces",
    "mesh_function",
    "mesh_parts",
    "pairs_needed",
    "project",
    "section_polygon",
    "sigma_schedule",
    "soft_silhouette",
    "soft_silhouette_auto",
    "stack_poses",
    "taper",
    "vertex_count",
    "vertex_normals",
]
MODULES = sorted(
    ".".join(p.relative_to(REPO).with_suffix("").parts).removesuffix(".__init__")
    for package in ("fit", "model")
    for p in (REPO / package).rglob("*.py")
)
MAX_LINES = 600


def test_the_public_names_are_pinned():
    """A name added to or dropped from the API is a decision: change this list with it."""
    assert fit.__all__ == FIT_API
    assert model.__all__ == MODEL_API


def test_every_public_name_resolves_and_help_lists_it():
    for name in FIT_API:
        assert getattr(fit, name) is not None, name
    for name in MODEL_API:
        assert callable(getattr(model, name)) or isinstance(getattr(model, name), type), name
    text = pydoc.render_doc(fit, renderer=pydoc.plaintext)
    missing = [n for n in FIT_API if not re.search(rf"\b{n}\b", text)]
    assert not missing


def test_unknown_names_are_an_attribute_error():
    with pytest.raises(AttributeError, match="no attribute 'fit_everything'"):
        fit.fit_everything  # noqa: B018


@pytest.mark.parametrize("name", MODULES)
def test_each_module_imports_alone(name):
    """Imported first, with no other `fit` module loaded, so an import circle shows."""
    saved = {k: v for k, v in sys.modules.items() if k.split(".")[0] in ("fit", "model")}
    for k in saved:
        del sys.modules[k]
    try:
        importlib.import_module(name)
    finally:
        for k in [k for k in sys.modules if k.split(".")[0] in ("fit", "model")]:
            del sys.modules[k]
        sys.modules.update(saved)


def _imports(path):
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module:
            yield node.module, [a.name for a in node.names]
        elif isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name, []


def test_nothing_below_the_command_line_imports_it_and_model_never_imports_fit():
    for path in sorted((REPO / "fit").rglob("*.py")):
        if path.name == "cli.py" and path.parent.name == "fit":
            continue
        for module, names in _imports(path):
            assert module != "fit.cli" and not (module == "fit" and "cli" in names), path
    for path in sorted((REPO / "model").rglob("*.py")):
        for module, _ in _imports(path):
            assert module.split(".")[0] != "fit", path


def test_no_module_is_over_600_lines():
    sizes = {
        str(p.relative_to(REPO)): len(p.read_text().splitlines())
        for package in ("fit", "model")
        for p in (REPO / package).rglob("*.py")
    }
    assert {p: n for p, n in sizes.items() if n > MAX_LINES} == {}


def test_each_module_says_what_it_is_in_its_first_line():
    for path in sorted(list((REPO / "fit").rglob("*.py")) + list((REPO / "model").rglob("*.py"))):
        doc = ast.get_docstring(ast.parse(path.read_text()))
        if path.name == "__init__.py" and doc is None and not path.read_text().strip():
            continue  # an empty package marker
        assert doc and len(doc.splitlines()[0]) > 20, path


def _quick_start() -> str:
    text = (REPO / "README.md").read_text()
    blocks = re.findall(r"## Python quick start\n\n```python\n(.*?)```", text, re.S)
    assert len(blocks) == 1
    return blocks[0]


def test_the_readme_quick_start_runs_as_written(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    os.symlink(REPO / "data", tmp_path / "data")
    exec(compile(_quick_start(), "README.md", "exec"), {})
    printed = capsys.readouterr().out
    iou = float(re.search(r"IoU ([0-9.]+)", printed).group(1))
    assert iou >= 0.9, printed
    assert fit.load_keyframes(tmp_path / "lock.json").bundles[0].topology.children == 2
    assert (tmp_path / "lock.glb").read_bytes()[:4] == b"glTF"


def _rgba(rgb, alpha):
    return np.dstack([np.broadcast_to(np.asarray(rgb, np.uint8), alpha.shape + (3,)), alpha])


@pytest.mark.parametrize(
    "how",
    ["white on black", "white on transparent", "black by alpha", "white by alpha over white"],
)
def test_one_mask_loader_reads_a_lock_drawn_by_alpha_too(tmp_path, how):
    lock = np.zeros((32, 40), bool)
    lock[8:20, 10:30] = True
    if how == "white on black":
        picture = np.where(lock, 255, 0).astype(np.uint8)
    elif how == "white on transparent":
        picture = _rgba((255, 255, 255), np.where(lock, 255, 0).astype(np.uint8))
        picture[~lock, :3] = 0
    elif how == "black by alpha":
        picture = _rgba((0, 0, 0), np.where(lock, 255, 0).astype(np.uint8))
    else:
        picture = _rgba((255, 255, 255), np.where(lock, 255, 0).astype(np.uint8))
    Image.fromarray(picture).save(tmp_path / "mask.png")
    np.testing.assert_array_equal(fit.read_mask(tmp_path / "mask.png"), lock)
    np.testing.assert_array_equal(fit.read_mask(picture), lock)


def test_fit_frames_refuses_bad_arguments_before_any_work():
    frame = REPO / "data" / "synthetic" / "lock_001.png"
    cases = [
        (dict(), "give --seed X,Y"),
        (dict(seed=(96, 54), masks=["a.png"]), "either --masks or --seed"),
        (dict(seed=[(96, 54), (96, 54)]), "2 seed"),
        (dict(seed=(96, 54), solver="adam"), "--solver must be bfgs or lm"),
        (dict(seed=(96, 54), children="many"), "--children takes a number"),
        (dict(seed=(96, 54), resume=True), "--resume needs --out"),
    ]
    for kwargs, message in cases:
        with pytest.raises(fit.HairfitError, match=re.escape(message)):
            fit.fit_frames([frame], **kwargs)


def test_paths_to_the_shipped_data_exist():
    """Modules that read the shipped samples find them from where they now live."""
    from fit.bench import fitting, raster
    from fit.demo import DATA

    assert raster.CONFIG.is_file() and fitting.DATA.is_dir() and DATA.is_dir()
