"""pyphongcl/spec.py: the one place build options are formed, the enumerable program list,
and the per-context cache in pyphongcl/_cl.py that is released with its context."""

from __future__ import annotations

import ast
import gc
import re
import weakref
from pathlib import Path

import numpy as np
import pyopencl as cl
import pytest

import pyphongcl as pp
from pyphongcl import _cl, spec, variants
from pyphongcl.variants import Variant

ROOT = Path(__file__).resolve().parent.parent
#: an option string: -DNAME, -D NAME, or any -cl-... flag
_OPTION = re.compile(r"(?:^|[\s\"'(])-(?:D\s*[A-Za-z_{]|cl-)")
#: files allowed to form option strings, with why
ALLOWED = {
    "pyphongcl/spec.py": "the spec layer itself",
    # clang's command line for the offline GPU compile: -cl-std is a compiler flag; the
    # programs' own options come from the exported .opts files
    "bench/registers.py": "the offline compiler's command line",
}


def _strings(path):
    """(line, text) of every string constant in `path` that is not a docstring, with the
    constant parts of f-strings."""
    tree = ast.parse(path.read_text())
    docstrings = set()
    for node in ast.walk(tree):
        body = getattr(node, "body", None)
        if isinstance(body, list) and body and isinstance(body[0], ast.Expr) and isinstance(
                body[0].value, ast.Constant) and isinstance(body[0].value.value, str):
            docstrings.add(id(body[0].value))
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, str) \
                and id(node) not in docstrings:
            yield node.lineno, node.value


def test_only_the_spec_layer_forms_build_options():
    offenders = []
    for folder in ("pyphongcl", "bench"):
        for path in sorted((ROOT / folder).rglob("*.py")):
            rel = path.relative_to(ROOT).as_posix()
            if rel in ALLOWED:
                continue
            for line, text in _strings(path):
                if _OPTION.search(" " + text):
                    offenders.append(f"{rel}:{line}: {text!r}")
    assert not offenders, "build options formed outside pyphongcl/spec.py:\n" + "\n".join(
        offenders)


def test_the_option_check_sees_an_option():
    """The scan above must catch the forms it is meant to catch."""
    for text in ("-DX=1", "-D KEY64", " -cl-mad-enable", "-DIN_T={t}"):
        assert _OPTION.search(" " + text), text
    for text in ("a-Dot", "x - D", "--device"):
        assert not _OPTION.search(" " + text), text


def test_spec_options_and_validation():
    s = spec.ProgramSpec("cull.cl", (("A", None), ("B", 2), ("C", "float")), "fast",
                         ("correct_div_sqrt",))
    assert s.build_options() == ("-cl-denorms-are-zero", "-cl-mad-enable",
                                 "-cl-fp32-correctly-rounded-divide-sqrt", "-DA", "-DB=2",
                                 "-DC=float")
    with pytest.raises(ValueError, match="precision"):
        spec.ProgramSpec("x.cl", precision="half")
    with pytest.raises(ValueError, match="flags"):
        spec.ProgramSpec("x.cl", flags=("fast_relaxed_math",))
    with pytest.raises(ValueError, match="defines"):
        spec.ProgramSpec("x.cl", (("-DX", 1),))
    with pytest.raises(ValueError, match="pass_"):
        spec.raster(key64=False)


def test_variant_spec_is_the_shading_program():
    v = Variant(precision="fast", has_point=True)
    assert v.spec().source == "phong.cl" and v.spec().precision == "fast"
    assert v.build_options() == v.spec().build_options()
    assert v.build_options()[:2] == spec.PRECISION_OPTIONS["fast"]


@pytest.mark.parametrize("target", spec.TARGETS)
def test_all_specs_name_every_program_the_library_builds(target):
    specs = variants.all_specs(target)
    files = {s.source for _, s in specs}
    expected = {"phong.cl", "encode.cl", "gbuffer.cl", "raster.cl"} | (
        {"cull.cl"} if target == "cpu" else set())
    assert expected <= files
    # every spec names a kernels/ file that exists
    for name, s in specs:
        assert s.text is not None or (_cl.kernel_dir() / s.source).is_file(), name


def test_frames_build_only_listed_programs(shader, monkeypatch):
    """Every program a frame of each kind builds is in all_specs up to its variant's
    scene-specific fields: the same source file and the same define names."""
    listed = {(s.source, tuple(sorted(d for d, _ in s.defines)))
              for _, s in variants.all_specs(shader.target)}
    seen = []
    real = _cl.ContextCache.entry

    def record(self, context, s):
        seen.append(s)
        return real(self, context, s)

    monkeypatch.setattr(_cl.ContextCache, "entry", record)
    g, mats, lights, _ = pp.scene.demo_scene(32, 24, lights=3)
    shader.shade(g, mats, lights, output="srgb8")
    sources = {s.source for s in seen}
    assert "phong.cl" in sources
    for s in seen:
        assert s.text is not None or (s.source, tuple(sorted(d for d, _ in s.defines))) in \
            listed or s.source == "phong.cl", s


def test_the_context_cache_is_released_with_its_context():
    device = pp.Shader().device
    ctx = cl.Context([device])
    queue = cl.CommandQueue(ctx)
    shader = pp.Shader(queue)
    g, mats, lights, _ = pp.scene.demo_scene(16, 16, lights=2)
    img = shader.shade(g, mats, lights)
    assert np.isfinite(img).all()
    cache = weakref.ref(_cl.context_cache(ctx))
    assert cache() is not None and cache().programs
    alive = weakref.ref(ctx)
    del shader, queue, ctx, img
    gc.collect()
    assert alive() is None, "a Shader's context outlived it (something holds it strongly)"
    assert cache() is None, "the context's program cache outlived the context"
