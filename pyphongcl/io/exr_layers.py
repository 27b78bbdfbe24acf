"""Which EXR channel is which G-buffer pass of which layer: the pass names read_gbuffer accepts
(pyphongcl's own, plain and Blender's), channel names split into (layer, pass, component), and
the errors that name a missing, incomplete or ambiguous pass with the channels present."""

from __future__ import annotations


# Pass names read_gbuffer accepts, in order of preference (the first complete one wins).
# Matching is case-insensitive. Vector passes take components X/Y/Z or R/G/B (any case).
_VECTOR_PASSES = {
    "position": ("P", "Position"),
    "normal": ("N", "Normal"),
    "view": ("V", "View"),
    "diffuse": ("diffuse", "albedo", "DiffCol", "Diffuse Color"),
    "ambient": ("ambient",),
    "specular": ("specular",),
    "ambient_light": ("ambient_light",),
}
# Scalar passes: "<pass>.<any one component>" (Depth.Z, IndexMA.X, shininess.V) or bare
# "<pass>" (a bare "Z" only without a layer prefix).
_SCALAR_PASSES = {
    "depth": ("Depth", "Z"),
    "material_id": ("material_id",),
    "index": ("IndexMA", "Material Index"),
    "shininess": ("shininess",),
    "roughness": ("roughness",),
}
_VECTOR_COMPONENT = {"x": 0, "y": 1, "z": 2, "r": 0, "g": 1, "b": 2}
_PASS_LABEL = {"position": "Position", "normal": "Normal", "view": "View",
               "diffuse": "diffuse colour", "ambient": "ambient", "specular": "specular",
               "ambient_light": "ambient_light", "depth": "Depth",
               "material_id": "material_id", "index": "material index",
               "shininess": "shininess", "roughness": "roughness"}


def _alias_prefix(head, alias):
    """The layer prefix if `head` is `alias` or ends with '.' + alias (case-insensitive)."""
    h, a = head.lower(), alias.lower()
    if h == a:
        return ""
    if h.endswith("." + a):
        return head[:len(head) - len(a) - 1]
    return None


def _classify(name):
    """(layer, kind, alias, component key) for a channel name, or None if not a known pass."""
    head, dot, comp = name.rpartition(".")
    if dot:
        c = _VECTOR_COMPONENT.get(comp.lower())
        if c is not None:
            for kind, aliases in _VECTOR_PASSES.items():
                for alias in aliases:
                    layer = _alias_prefix(head, alias)
                    if layer is not None:
                        return layer, kind, alias, c
        for kind, aliases in _SCALAR_PASSES.items():
            for alias in aliases:
                layer = _alias_prefix(head, alias)
                if layer is not None and comp:
                    return layer, kind, alias, comp
    for kind, aliases in _SCALAR_PASSES.items():
        for alias in aliases:
            layer = _alias_prefix(name, alias)
            if layer is not None and not (alias == "Z" and layer):
                return layer, kind, alias, ""
    return None


def _layer_label(layer):
    return repr(layer) if layer else "'' (no layer prefix)"


def _summarise(names, limit=40):
    names = list(names)
    shown = ", ".join(names[:limit])
    return shown + (f", ... ({len(names) - limit} more)" if len(names) > limit else "")


def _layers(exr):
    """{layer: {kind: {alias: {component: full channel name}}}}."""
    layers: dict[str, dict[str, dict[str, dict[str, str]]]] = {}
    for full in exr.channels:
        hit = _classify(full)
        if hit is None:
            continue
        layer, kind, alias, comp = hit
        comps = layers.setdefault(layer, {}).setdefault(kind, {}).setdefault(alias, {})
        if comp in comps and kind in _VECTOR_PASSES:
            raise ValueError(f"{exr.path}: layer {_layer_label(layer)}: channels "
                             f"{comps[comp]!r} and {full!r} are the same component of the "
                             f"{_PASS_LABEL[kind]} pass")
        comps[comp] = full
    return layers


def _resolve(exr, layer, passes, kind):
    """The channel names of one pass of `layer` (3 for vectors, 1 for scalars), or None."""
    found = passes.get(kind)
    if not found:
        return None
    table = _VECTOR_PASSES if kind in _VECTOR_PASSES else _SCALAR_PASSES
    partial = []
    for alias in table[kind]:
        comps = found.get(alias)
        if not comps:
            continue
        if kind in _VECTOR_PASSES:
            if len(comps) == 3:
                return [comps[i] for i in range(3)]
        elif len(comps) == 1:
            return list(comps.values())
        else:
            raise ValueError(f"{exr.path}: layer {_layer_label(layer)}: the "
                             f"{_PASS_LABEL[kind]} pass has several channels "
                             f"({', '.join(sorted(comps.values()))}); expected one")
        partial.extend(comps.values())
    raise ValueError(f"{exr.path}: layer {_layer_label(layer)}: incomplete "
                     f"{_PASS_LABEL[kind]} pass: only {', '.join(sorted(partial))}; "
                     "expected 3 components (X, Y, Z or R, G, B)")


def _expected_names(kind):
    aliases = (_VECTOR_PASSES.get(kind) or _SCALAR_PASSES[kind])
    if kind in _VECTOR_PASSES:
        return " or ".join(f"{a}.X/Y/Z" if kind in ("position", "normal", "view")
                           else f"{a}.R/G/B" for a in aliases)
    return " or ".join(aliases)


def _missing(exr, layer, kind, why=""):
    return ValueError(
        f"{exr.path}: layer {_layer_label(layer)}: missing the {_PASS_LABEL[kind]} pass"
        f"{why} (channels {_expected_names(kind)}, optionally with a 'Layer.' prefix); "
        f"channels present: {_summarise(exr.channels)}")
