"""Sphinx configuration of the pyphongcl documentation (built by .ci/docs with -W: warnings
are errors, broken cross-references fail the build)."""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# the checkout's pyphongcl (and its kernels/) wins over an installed wheel: the docs describe
# the tree they are built from
sys.path.insert(0, str(ROOT))

import pyphongcl  # noqa: E402

project = "pyphongcl"
author = "the pyphongcl developers"
copyright = "pyphongcl developers"
release = version = pyphongcl.__version__

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.mathjax",
    "myst_parser",
    "sphinx_gallery.gen_gallery",
    "pyphongcl_api",
]
sys.path.insert(0, str(Path(__file__).parent / "_ext"))

source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
exclude_patterns = ["_build", "_generated", "gallery/*", "Thumbs.db", ".DS_Store"]
default_role = "literal"  # `name` in docstrings is code, as in Markdown
# every cross-reference must resolve (-W makes a broken one fail the build), except types of
# other libraries (no intersphinx: the build needs no network) and private base classes
nitpicky = True
nitpick_ignore_regex = [
    ("py:class", r"(numpy|np|pyopencl|cl|trimesh|OpenImageIO|dask|distributed)(\..*)?"),
    ("py:class", r"(numpy\.)?typing\..*|ArrayLike|DTypeLike|NDArray|npt\..*"),
    ("py:class", r"pyphongcl(\.\w+)*\._\w+"),
    # the standard library's types (no intersphinx) and the typed modules' local aliases
    ("py:class", r"(os|pathlib|collections\.abc|typing)\.\w+|Path|Array|Self"),
    ("py:class", r"ShadowMaps|LightSets|DeviceSpec"),   # lights, reference, device aliases
    # internals (not in the API reference) named by the hints of pyphongcl.precision, culling,
    # Shader.rasterize (RasterGBuffer: a DeviceGBuffer, its docstring says more), list_devices
    ("py:class", r"(pyphongcl\.passes\.upload\.)?DevicePlanes|ShadingInputs|RangedLights"),
    ("py:class", r"(pyphongcl\.shadows\.)?DeviceDepth|(pyphongcl\.spec\.)?ProgramSpec"),
    ("py:class", r"(pyphongcl\.passes\.raster_gbuffer\.)?RasterGBuffer"),
    ("py:class", r"(pyphongcl\.device\.)?DeviceEntry"),
]

myst_enable_extensions = ["dollarmath", "amsmath", "colon_fence", "deflist"]
myst_heading_anchors = 3

autodoc_member_order = "bysource"
autodoc_default_options = {"members": True}
autodoc_typehints = "description"


html_theme = "furo"
html_title = f"pyphongcl {release}"
html_static_path = []

sphinx_gallery_conf = {
    "examples_dirs": "gallery",
    "gallery_dirs": "auto_gallery",
    "filename_pattern": r"/plot_",
    "within_subsection_order": "FileNameSortKey",
    "download_all_examples": False,
    "remove_config_comments": True,
    # a failing example fails the build: the gallery is a test too
    "abort_on_example_error": True,
    "only_warn_on_example_error": False,
    "show_memory": False,
    "matplotlib_animations": False,
}
