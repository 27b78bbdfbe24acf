"""The ``pyphongcl-api`` directive: the API reference of every name in ``pyphongcl.__all__``.

It emits one autodoc directive per public name, addressed through the package
(``pyphongcl.Shader``, not the module that defines it), so the reference follows the code when
modules move: a name added to ``__all__`` appears, a name dropped disappears, and no private
module path is written in the docs. Modules in ``__all__`` (``culling``, ``precision``,
``reference``) get their own section with their members.
"""

from __future__ import annotations

import inspect
import io

from docutils import nodes
from docutils.core import publish_doctree
from docutils.statemachine import StringList
from sphinx.util.docutils import SphinxDirective
from sphinx.util.nodes import nested_parse_with_titles

import pyphongcl

# the order of the sections on the page; names not listed fall into "Other names"
GROUPS = [
    ("Shading", ["Shader", "DeviceGBuffer", "DeviceImage"]),
    ("Inputs", ["GBuffer", "Material", "PointLights", "SpotLights", "DirectionalLights",
                "ShadowMap", "specular_normalisation"]),
    ("Scenes and cameras", ["Camera", "MeshScene", "Texture", "load_scene"]),
    ("Files and images", ["read_gbuffer", "write_gbuffer", "read_image", "write_image",
                          "tone_map", "TONEMAPS"]),
    ("Colour", ["linear_to_srgb", "srgb_to_linear", "to_rgb8"]),
    ("Devices and variants", ["choose_device", "describe_devices", "list_devices", "Variant",
                              "PRECISIONS"]),
]


def _directive(name):
    obj = getattr(pyphongcl, name)
    if inspect.isclass(obj):
        return [f".. autoclass:: pyphongcl.{name}", "   :members:", ""]
    if callable(obj):
        return [f".. autofunction:: pyphongcl.{name}", ""]
    return [f".. autodata:: pyphongcl.{name}", "   :annotation:", ""]


def _section(title, names):
    return [title, "-" * len(title), ""] + [line for n in names for line in _directive(n)]


class PyphongclAPI(SphinxDirective):
    has_content = False

    def run(self):
        public = list(pyphongcl.__all__)
        modules = [n for n in public if inspect.ismodule(getattr(pyphongcl, n))]
        listed = {n for _, names in GROUPS for n in names}
        lines = []
        for title, names in GROUPS:
            present = [n for n in names if n in public]
            if present:
                lines += _section(title, present)
        other = [n for n in public if n not in listed and n not in modules]
        if other:
            lines += _section("Other names", other)
        for mod in modules:
            title = f"pyphongcl.{mod}"
            lines += [title, "-" * len(title), "",
                      f".. automodule:: pyphongcl.{mod}", "   :members:", ""]
        content = StringList(lines, source="pyphongcl.__all__")
        container = nodes.section()
        container.document = self.state.document
        nested_parse_with_titles(self.state, content, container)
        return container.children


def _parses_cleanly(text):
    """Whether docutils reads ``text`` as reStructuredText without a warning."""
    stream = io.StringIO()
    settings = {"report_level": 2, "halt_level": 5, "warning_stream": stream,
                "default_role": "literal", "file_insertion_enabled": False,
                "raw_enabled": False}
    try:
        publish_doctree(text, settings_overrides=settings)
    except Exception:  # noqa: BLE001 (any failure to parse means: show it verbatim)
        return False
    return not stream.getvalue()


def plain_text_docstrings(app, what, name, obj, options, lines):
    """pyphongcl's docstrings are plain text (ASCII formulas, Markdown-like tables), not
    reStructuredText. One that reads cleanly as reST is kept (inline `code` then renders as
    code); any other is shown verbatim as a literal block, so no docstring can break the
    -W build or be mangled into wrong formulas."""
    text = "\n".join(lines)
    if not text.strip() or _parses_cleanly(text):
        return
    lines[:] = ["::", ""] + ["    " + line if line else "" for line in text.splitlines()] + [""]


def setup(app):
    app.add_directive("pyphongcl-api", PyphongclAPI)
    # after napoleon (priority 500), which would otherwise read the verbatim block
    app.connect("autodoc-process-docstring", plain_text_docstrings, priority=600)
    return {"parallel_read_safe": True, "version": "1"}
