"""An OBJ's material library as the texture finder needs it: each material's `map_Kd` file name
(its options parsed and reported, not applied) and the folders to look for it in."""

from __future__ import annotations

import os
import re

#: MTL map options and their most arguments (numeric ones: as many numbers as follow)
_MAP_OPTIONS = {"-blendu": 1, "-blendv": 1, "-boost": 1, "-mm": 2, "-o": 3, "-s": 3, "-t": 3,
                "-texres": 1, "-clamp": 1, "-bm": 1, "-imfchan": 1, "-type": 1, "-cc": 1}
_NUMERIC_OPTIONS = ("-boost", "-mm", "-o", "-s", "-t", "-texres", "-bm")


def _is_number(text):
    try:
        float(text)
    except ValueError:
        return False
    return True


def _map_file_name(rest):
    """(file name, options given) of an MTL map statement's arguments (after `map_Kd`)."""
    tokens = list(re.finditer(r"\S+", rest))
    i, options = 0, []
    while i < len(tokens) - 1 and tokens[i].group().lower() in _MAP_OPTIONS:
        opt = tokens[i].group().lower()
        i += 1
        for _ in range(_MAP_OPTIONS[opt]):   # keep at least one token for the file name
            if i >= len(tokens) - 1 or (opt in _NUMERIC_OPTIONS
                                        and not _is_number(tokens[i].group())):
                break
            i += 1
        options.append(opt)
    if i >= len(tokens):
        return "", options
    return rest[tokens[i].start():].strip(), options


def _obj_textures(path):
    """{newmtl name: (map_Kd file name, options, folders to look in)} from an OBJ's material
    library: the first `mtllib` (as trimesh reads it), relative to the OBJ."""
    obj_dir = os.path.dirname(os.path.abspath(path))
    mtl = None
    with open(path, "rb") as f:
        for raw in f:
            at = raw.find(b"mtllib")
            if at >= 0:
                mtl = raw[at + 6:].decode("utf-8", "replace").strip()
                break
    if not mtl:
        return {}
    mtl_path = os.path.join(obj_dir, mtl.replace("\\", "/"))
    if not os.path.isfile(mtl_path):
        return {}
    with open(mtl_path, "rb") as f:
        text = f.read().decode("utf-8", "replace")
    dirs = (os.path.dirname(os.path.abspath(mtl_path)), obj_dir)
    out, name = {}, None
    for line in text.splitlines():
        split = line.strip().split()
        if len(split) <= 1:
            continue
        key = split[0].lower()
        if key == "newmtl":
            name = " ".join(split[1:])
        elif key == "map_kd" and name is not None:
            fname, options = _map_file_name(line.strip()[len(split[0]):])
            out[name] = (fname, options, dirs)
    return out


def _find_file(fname, dirs):
    """The first existing file of `fname` (an MTL's name: backslashes as folder separators)
    in `dirs`, then its base name there; None if none exists."""
    fname = fname.replace("\\", "/")
    for candidate in [os.path.join(d, fname) for d in dirs] + \
            [os.path.join(d, os.path.basename(fname)) for d in dirs]:
        if os.path.isfile(candidate):
            return candidate
    return None
