"""The one source of every layout that Python and the OpenCL kernels share.

Each packed array is a table of named rows (planes): the host packs it by name with
`Rows.pack`, the kernels read it by the names in kernels/layout.h, which this module writes:

    python -m pyphongcl.layout --write      # regenerate kernels/layout.h (tests check it is current)

| layout            | kernel prefix | rows (planes of n entries each)                              |
|-------------------|---------------|--------------------------------------------------------------|
| MATERIAL          | MAT_          | ka rgb, kd rgb, ks rgb, n, c(n): one column per material     |
| POINT_LIGHTS      | PL_           | position xyz (camera-relative), intensity rgb                |
| DIR_LIGHTS        | DL_           | to-light unit vector xyz, intensity rgb                      |
| RANGED_LIGHTS     | RL_           | position, intensity, r^2, linear a and b, 1/r^4, invsq flag, |
|                   |               | 1/d_min^2, d_min^2, spot axis, cos(outer), spot scale        |
| RASTER_CAMERA     | CAM_          | kernels/raster.cl's camera block (pyphongcl/passes/raster.py)|
| UPLOAD_COUNTERS   | CNT_          | kernels/gbuffer.cl's check counters                          |
| RASTER_COUNTERS   | RC_           | kernels/raster.cl's big-triangle counters                    |
| BIG_TRIANGLE_F/_I | BTF_, BTI_    | kernels/raster.cl's big-triangle records (one per triangle)  |
| TEXTURE_F/_I      | TXF_, TXI_    | base-colour textures, one column per material: kd rgb (the   |
|                   |               | texture's factor); first texel, width, height (0: untextured)|
| SHADOW_LIGHTS     | SL_           | shadowed lights (kernels/shadow.h): a point flag, the        |
|                   |               | RANGED_LIGHTS rows (from SL_RANGED), their map: first face,  |
|                   |               | faces, size, PCF, biases                                     |
| SHADOW_FACES(_I)  | SF_, SFI_     | one column per map face: clip matrix (device frame), texel   |
|                   |               | size at w = 1; first texel in the depth buffer               |
| SHADOW_RASTER_F/_I| SRF_, SRI_    | the depth-only rasteriser's faces (kernels/raster.cl)        |
| SHADOW_UNITS      | SU_           | its work units: (chunk of triangles, face)                   |
| SHADOW_TRI_F/_I   | STF_, STI_    | its per (triangle, face) records                             |
| SHADOW_ENTRY      | SE_           | its tile lists' entries (copies of the records' fields)      |
| SHADOW_COUNTERS   | SC_           | its list length                                              |

Scalar records (Struct, written to layout.h as C structs): SHADE_UNIFORMS (the shading
kernel's counts, sizes and colours), CULL_LEVEL (one level of tile_lights).

Tables of the shading kernel (pyphongcl/passes/shading.py packs them): `lights`, the unranged
lights: the POINT_LIGHTS rows of n_point lights, then the DIR_LIGHTS rows of n_dir (one table:
on the gpu target in __constant memory); `scene`: the MATERIAL rows of n_materials, the
RANGED_LIGHTS rows of n_ranged, the SHADOW_LIGHTS rows of n_shadow, the SHADOW_FACES rows of
n_shadow_faces, in that order (each kind's offset the rows before it times their counts).

Per-pixel material planes: PIXEL_CHANNELS in this order, each present channel packed as its
planes (3 for colours, 1 for n) in one buffer; a variant's PIXEL_PLANES define holds one bit per
packed channel (PIXEL_BITS), from which the kernel derives each channel's plane offset.
PLANE_PAD: planes are padded to a multiple of this many pixels (a multiple of every LANES);
LIST_PAD: the slack after each per-tile light list (kernels/cull.cl writes padding there).
Texels: every texture of a scene in one buffer, TEXEL_CHANNELS (linear RGB) reals per texel,
rows from the top of the image; texture m's texel (i, j) is texel TXI_OFFSET + j * width + i.
"""

from __future__ import annotations

import argparse
import sys
import numpy as np


class Rows:
    """A packed layout: named fields of `width` consecutive rows each."""

    def __init__(self, name, prefix, fields):
        self.name, self.prefix = name, prefix
        self.fields, self.offset = tuple(fields), {}
        at = 0
        for field, width in self.fields:
            self.offset[field] = at
            at += width
        self.size = at

    def rows(self, field):
        """The slice of rows of `field`."""
        width = dict(self.fields)[field]
        return slice(self.offset[field], self.offset[field] + width)

    def pack(self, count, dtype=np.float64, **values):
        """A (size, count) array with every field given by name: a scalar, or `count * width`
        values ((count,), (count, width), or (width,) for count 1); a missing or unknown field
        is an error."""
        names = {f for f, _ in self.fields}
        if set(values) != names:
            raise TypeError(f"{self.name}.pack: missing {sorted(names - set(values))}, "
                            f"unknown {sorted(set(values) - names)}")
        out = np.empty((self.size, count), dtype)
        for field, width in self.fields:
            v = np.asarray(values[field], np.float64)
            if v.ndim == 0:
                out[self.rows(field)] = v
            elif v.size == count * width:
                out[self.rows(field)] = v.reshape(count, width).T
            else:
                raise ValueError(f"{self.name}.pack: {field} has shape {v.shape}, expected "
                                 f"({count}, {width})")
        return out

    def defines(self):
        lines = [f"/* {self.name}: {self.size} rows */"]
        lines += [f"#define {self.prefix}{f.upper()} {self.offset[f]}" for f, _ in self.fields]
        lines.append(f"#define {self.prefix}ROWS {self.size}")
        return lines


class Struct:
    """A C struct of scalars that the host writes as one numpy record and a kernel reads
    through one pointer (once, at its entry): `fields` of (name, "int" | "real", count), in
    order, ints first by convention so that the reals' alignment costs at most one pad.
    `real` is float or double by precision (kernels/real.h); numpy's aligned layout is C's."""

    def __init__(self, name, ctype, fields):
        self.name, self.ctype, self.fields = name, ctype, tuple(fields)
        self._names = frozenset(f for f, _, _ in self.fields)
        self._dtypes = {}

    def dtype(self, real):
        """The numpy record type for the device type `real` (float32 or float64)."""
        real = np.dtype(real)
        if real not in self._dtypes:   # made once: packing runs for every launch
            kinds = {"int": np.int32, "real": real}
            self._dtypes[real] = np.dtype([(f, kinds[k], (n,)) if n > 1 else (f, kinds[k])
                                           for f, k, n in self.fields], align=True)
        return self._dtypes[real]

    def pack(self, real, **values):
        """A one-record array with every field given by name (a missing or unknown one is an
        error)."""
        if values.keys() != self._names:
            raise TypeError(f"{self.name}.pack: missing {sorted(self._names - set(values))}, "
                            f"unknown {sorted(set(values) - self._names)}")
        # one record from one tuple (a field at a time cost 0.1 ms a launch, 22 fields),
        # into zeros: the padding bytes are part of the memo's key (passes/memo.py)
        out = np.zeros(1, self.dtype(real))
        out[0] = tuple(values[f] for f, _, _ in self.fields)
        return out

    def declaration(self):
        lines = [f"/* {self.name} (pyphongcl/layout.py Struct) */", "typedef struct {"]
        for f, k, n in self.fields:
            lines.append(f"    {k} {f}{f'[{n}]' if n > 1 else ''};")
        lines.append(f"}} {self.ctype};")
        return lines


MATERIAL = Rows("MATERIAL", "MAT_", [("ka", 3), ("kd", 3), ("ks", 3), ("n", 1), ("norm", 1)])
POINT_LIGHTS = Rows("POINT_LIGHTS", "PL_", [("pos", 3), ("intensity", 3)])
DIR_LIGHTS = Rows("DIR_LIGHTS", "DL_", [("dir", 3), ("intensity", 3)])
RANGED_LIGHTS = Rows("RANGED_LIGHTS", "RL_", [
    ("pos", 3), ("intensity", 3),
    ("r2", 1),                 # range^2 (inf: unbounded spot)
    ("lin_a", 1),              # linear falloff: att = clamp(b - d a, 0, 1), a = 1 / (r - s)
    ("lin_b", 1),              #   b = r / (r - s)
    ("inv_r4", 1),             # inverse-square window: 1 / r^4
    ("invsq", 1),              # 1 where the falloff is inverse-square, else 0
    ("inv_dmin2", 1),          # 1 / d_min^2 (the guard's gain)
    ("dmin2", 1),              # d_min^2
    ("axis", 3),               # spot axis (where the light travels)
    ("cos_outer", 1),
    ("spot_scale", 1),         # 1 / (cos(inner) - cos(outer))
])
#: the shading kernel's scalars (kernels/phong.cl shade), one record per launch
SHADE_UNIFORMS = Struct("SHADE_UNIFORMS", "shade_uniforms", [
    ("n_groups", "int", 1),    # work-items that shade (LANES pixels each)
    ("plane", "int", 1),       # plane stride of the G-buffer planes (a multiple of LANES)
    ("width", "int", 1), ("height", "int", 1), ("npix", "int", 1),
    ("n_materials", "int", 1), ("n_point", "int", 1), ("n_dir", "int", 1),
    ("n_ranged", "int", 1), ("n_shadow", "int", 1), ("n_shadow_faces", "int", 1),
    ("tile_w", "int", 1), ("tile_h", "int", 1), ("tiles_x", "int", 1),
    ("tile_capacity", "int", 1),   # TILED: entries a tile list holds
    ("n_spheres", "int", 1),   # TILE_LOCAL: bounding spheres (a multiple of the lanes)
    ("accumulate", "int", 1),  # 1: add this launch's lights to out (a split frame)
    # ERROR_BOUND: where the tile maxima this launch raises start, in tiles after the bound
    # plane: 0, or n_tiles for the second region (passes/bound.py)
    ("tile_region", "int", 1),
    # SELECT_TILES: the int bits of the float32 tolerance; a work-item shades only where a
    # tile it lies in has its maximum above it (bits order as non-negative floats)
    ("select_above", "int", 1),
    ("select_region", "int", 1),  # where the maxima it selects by start, as tile_region
    ("select_first", "int", 1),   # the launch's first work-item (TILE_LOCAL: tile)
    ("ambient", "real", 3),    # Ia rgb (unless AMBIENT_PER_PIXEL)
    ("background", "real", 3),
    ("camera", "real", 3),     # camera position in the device frame (unless VIEW_PER_PIXEL)
])
#: one level of kernels/cull.cl tile_lights, one record per launch
CULL_LEVEL = Struct("CULL_LEVEL", "cull_level", [
    ("n_tiles", "int", 1), ("tiles_x", "int", 1),
    ("n_all", "int", 1),       # every light's sphere planes: stride (a multiple of V)
    ("par_stride", "int", 1), ("par_cap", "int", 1), ("par_x", "int", 1),   # parent level
    ("ratio", "int", 1),       # tiles per parent tile side; 0: no parent level
    ("capacity", "int", 1),
    ("compact", "int", 1),     # 1: also write the survivors' spheres (for the level below)
    ("out_stride", "int", 1),
])
RASTER_CAMERA = Rows("RASTER_CAMERA", "CAM_", [
    ("m", 9),                  # 3x3 row-major: h = M v (homogeneous pixel coordinates)
    ("dx", 3), ("dy", 3), ("d0", 3),   # pixel ray d(px, py) = DX px + DY py + D0
    ("unused", 3),
    ("near", 1),
    ("sign", 1),               # sign of det M
    ("scale", 1),              # power of two: uploaded corners are world / CAM_SCALE
])
UPLOAD_COUNTERS = Rows("UPLOAD_COUNTERS", "CNT_", [
    ("nonfinite", 1),          # non-finite values on valid pixels
    ("negative", 1),           # negative values on valid pixels (position, view: zero vectors)
    ("any", 1),                # planarize: a value > 0 on a valid pixel; resolve_ids: background
    ("max_id", 1),             # resolve_ids: the largest material id
])
RASTER_COUNTERS = Rows("RASTER_COUNTERS", "RC_", [
    ("big", 1),                # triangles handed to the big-triangle kernel
    ("max_tiles", 1),          # most tiles of one big triangle
    ("unused", 2),
])
#: a big triangle's record (one per triangle, row-major): floats, then ints
BIG_TRIANGLE_F = Rows("BIG_TRIANGLE_F", "BTF_", [
    ("edges", 9),              # a, b, c per edge (interior positive)
    ("pa", 1), ("pb", 1), ("pc", 1),   # the depth plane along the pixel ray
    ("hp", 1),
    ("unused", 3),
])
BIG_TRIANGLE_I = Rows("BIG_TRIANGLE_I", "BTI_", [
    ("x0", 1), ("y0", 1), ("x1", 1), ("y1", 1),   # inclusive pixel box
    ("tri", 1),                # triangle id
    ("own", 1),                # edge ownership bits (top-left rule)
    ("unused", 2),
])
#: a scene's base-colour textures per material (kernels/raster.cl raster_resolve_textured,
#: kernels/texture.h), column m = material m: floats, then ints
TEXTURE_F = Rows("TEXTURE_F", "TXF_", [
    ("kd", 3),                 # the material's diffuse: the texture's factor (alone: untextured)
])
TEXTURE_I = Rows("TEXTURE_I", "TXI_", [
    ("offset", 1),             # first texel in the packed texel buffer
    ("width", 1), ("height", 1),   # texels; width 0: no texture (the constant kd)
])
#: shadowed lights (pyphongcl/shadows.py, kernels/shadow.h), one column per light: the
#: RANGED_LIGHTS fields (a directional light: pos = the to-light unit vector, r2 = inf and
#: neutral falloff), then its map's faces and filter
SHADOW_LIGHTS = Rows("SHADOW_LIGHTS", "SL_", [
    ("point", 1),              # 1: point or spot light (pos is a position), 0: directional
    *RANGED_LIGHTS.fields,     # as RANGED_LIGHTS, from row SL_RANGED (kernels/shadow.h)
    ("face0", 1), ("faces", 1),   # its first face (SHADOW_FACES column) and face count
    ("width", 1), ("height", 1),  # texels per face
    ("pcf", 1),                # filter kernel size n (n x n taps)
    ("bias", 1),               # depth bias, in the map's depth units
    ("normal_offset", 1),      # normal offset, in texels
])
#: the first row of the RANGED_LIGHTS rows inside SHADOW_LIGHTS
SHADOW_RANGED_ROW = SHADOW_LIGHTS.offset[RANGED_LIGHTS.fields[0][0]]
#: one column per shadow-map face
SHADOW_FACES = Rows("SHADOW_FACES", "SF_", [
    ("m", 16),                 # 4x4 row-major: clip = M (p, 1), p in the device frame
    ("texel", 1),              # device-frame size of one texel at clip w = 1
])
SHADOW_FACES_I = Rows("SHADOW_FACES_I", "SFI_", [
    ("texel0", 1),             # the face's first texel in the depth buffer
])
#: the depth-only rasteriser's faces (kernels/raster.cl, SHADOW_DEPTH), one column per face
SHADOW_RASTER_F = Rows("SHADOW_RASTER_F", "SRF_", [
    ("m", 16),                 # 4x4 row-major: clip = M (v, 1), v an uploaded corner
])
SHADOW_RASTER_I = Rows("SHADOW_RASTER_I", "SRI_", [
    ("width", 1), ("height", 1), ("tiles_x", 1), ("tiles_y", 1),
    ("tile0", 1),              # the face's first tile in the per-tile arrays
    ("texel0", 1),             # the face's first texel in the depth buffer
])
#: its work units, row-major: a chunk of SHADOW_CHUNK consecutive triangles and a face whose
#: frustum the chunk's bounding sphere meets (the others are culled on the host)
SHADOW_UNITS = Rows("SHADOW_UNITS", "SU_", [("chunk", 1), ("face", 1)])
#: its record per (triangle, face), row-major: floats, then ints
SHADOW_TRI_F = Rows("SHADOW_TRI_F", "STF_", [
    ("edges", 9),              # a, b, c per edge (interior positive)
    ("z", 3),                  # NDC depth = za px + zb py + zc (texel coordinates)
])
SHADOW_TRI_I = Rows("SHADOW_TRI_I", "STI_", [
    ("x0", 1), ("y0", 1), ("x1", 1), ("y1", 1),   # inclusive texel box (x0 > x1: culled)
    ("own", 1),                # edge ownership bits (top-left rule)
    ("face", 1),
    ("unused", 2),
])
#: an entry of a tile's list: a copy of the record's fields the tile needs (read in order, one
#: cache line, instead of a random access into the records); ints as their float bit patterns
SHADOW_ENTRY = Rows("SHADOW_ENTRY", "SE_", [
    ("edges", 9), ("z", 3),
    ("y0", 1), ("y1", 1),      # the record's rows (as_float of the int)
    ("own", 1),                # edge ownership bits (as_float of the int)
    ("unused", 1),
])
SHADOW_COUNTERS = Rows("SHADOW_COUNTERS", "SC_", [
    ("total", 1),              # entries in all tile lists
    ("unused", 3),
])
LAYOUTS = (MATERIAL, POINT_LIGHTS, DIR_LIGHTS, RANGED_LIGHTS, RASTER_CAMERA,
           UPLOAD_COUNTERS, RASTER_COUNTERS, BIG_TRIANGLE_F, BIG_TRIANGLE_I, TEXTURE_F,
           TEXTURE_I, SHADOW_LIGHTS, SHADOW_FACES, SHADOW_FACES_I, SHADOW_RASTER_F,
           SHADOW_RASTER_I, SHADOW_UNITS, SHADOW_TRI_F, SHADOW_TRI_I, SHADOW_ENTRY,
           SHADOW_COUNTERS)
#: the kernels' scalar records
STRUCTS = (SHADE_UNIFORMS, CULL_LEVEL)

#: per-pixel material channels, in packing order, with their plane counts and PIXEL_PLANES bits
PIXEL_CHANNELS = (("ambient", 3), ("diffuse", 3), ("specular", 3), ("shininess", 1))
PIXEL_BITS = {name: 1 << i for i, (name, _) in enumerate(PIXEL_CHANNELS)}
#: where a material channel comes from (the *_SRC defines)
SRC_CONST, SRC_TABLE, SRC_PIXEL = 0, 1, 2
#: planes are padded to a multiple of this many pixels (a multiple of every LANES)
PLANE_PAD = 16
#: slack entries after each per-tile light list
LIST_PAD = 16
#: lights a tile's list holds in local memory (gpu target, one work-group per tile)
TILE_LIST_LOCAL = 1024
#: reals per tile in the tile-bounds buffer (two boxes of lo xyz_, hi xyz_)
BOUNDS_STRIDE = 16
#: reals per texel in the packed texture buffer (linear RGB)
TEXEL_CHANNELS = 3
#: texels per side of the depth-only rasteriser's tiles (kernels/raster.cl SHADOW_DEPTH)
SHADOW_TILE = 16
#: triangles per work unit of the depth-only rasteriser (culled together by a sphere)
SHADOW_CHUNK = 64
#: shadow-map texels on the device are stored in SHADOW_BLOCK x SHADOW_BLOCK blocks, each
#: contiguous (one 64-byte cache line), the blocks row by row: a filter's footprint touches
#: one to four lines, and neighbouring pixels share them (kernels/shadow.h, raster.cl)
SHADOW_BLOCK = 4


def shadow_texel_index(i, j, width):
    """Offset of texel (column i, row j) in a face of `width` texels on the device (blocked:
    SHADOW_BLOCK x SHADOW_BLOCK blocks, row by row)."""
    b = SHADOW_BLOCK
    bw = -(-width // b)
    return ((j // b) * bw + i // b) * (b * b) + (j % b) * b + i % b


def shadow_face_texels(width, height):
    """Texels a face of width x height occupies on the device (padded to whole blocks)."""
    b = SHADOW_BLOCK
    return (-(-width // b)) * (-(-height // b)) * b * b


def pixel_plane_offsets(bits):
    """{channel: first plane} inside the per-pixel material buffer for PIXEL_PLANES `bits`."""
    out, at = {}, 0
    for name, planes in PIXEL_CHANNELS:
        if bits & PIXEL_BITS[name]:
            out[name] = at
            at += planes
    return out


def header_path():
    from ._cl import kernel_dir

    return kernel_dir() / "layout.h"


def header_text():
    lines = ["/* The packed layouts the host and the kernels share: the rows of every packed table",
             " * (PREFIX_FIELD: first row of FIELD), the scalar records (C structs) and the constants.",
             " * Generated by `python -m pyphongcl.layout --write` from pyphongcl/layout.py: do not",
             " * edit by hand (tests/test_layout.py checks that it is current). */",
             "#ifndef PYPHONGCL_LAYOUT_H", "#define PYPHONGCL_LAYOUT_H", ""]
    for rows in LAYOUTS:
        lines += rows.defines() + [""]
    lines.append(f"#define SL_RANGED {SHADOW_RANGED_ROW}   /* the RANGED_LIGHTS rows in SHADOW_LIGHTS */")
    lines += ["", "/* the scalar records: they hold `real`, so only after kernels/real.h */",
              "#if defined(PYPHONGCL_REAL_H)"]
    for st in STRUCTS:
        lines += st.declaration()
    lines += ["#endif", ""]
    lines.append("/* material channel sources (*_SRC) */")
    lines += [f"#define SRC_{n} {v}" for n, v in (("CONST", SRC_CONST), ("TABLE", SRC_TABLE),
                                                  ("PIXEL", SRC_PIXEL))]
    lines += ["", "/* per-pixel material planes: PIXEL_PLANES bits and planes per channel */"]
    for name, planes in PIXEL_CHANNELS:
        lines.append(f"#define PIX_BIT_{name.upper()} {PIXEL_BITS[name]}")
        lines.append(f"#define PIX_PLANES_{name.upper()} {planes}")
    lines += ["", f"#define PLANE_PAD {PLANE_PAD}", f"#define LIST_PAD {LIST_PAD}",
              f"#define TILE_LIST_LOCAL {TILE_LIST_LOCAL}",
              f"#define BOUNDS_STRIDE {BOUNDS_STRIDE}",
              f"#define TEXEL_CHANNELS {TEXEL_CHANNELS}",
              f"#define SHADOW_TILE {SHADOW_TILE}", f"#define SHADOW_CHUNK {SHADOW_CHUNK}",
              f"#define SHADOW_BLOCK {SHADOW_BLOCK}",
              "", "#endif", ""]
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m pyphongcl.layout",
                                 description="print or write kernels/layout.h")
    ap.add_argument("--write", action="store_true", help="write kernels/layout.h")
    a = ap.parse_args(argv)
    if a.write:
        header_path().write_text(header_text())
    else:
        sys.stdout.write(header_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
