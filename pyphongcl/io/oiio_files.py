"""OpenImageIO plumbing of pyphongcl.io: the module itself (imported on first use, with a clear
error when missing) and, for the files it writes, EXR channel specs and the write to a
temporary name then rename that keeps a file from ever being left truncated."""

from __future__ import annotations

import os


def _oiio():
    try:
        import OpenImageIO as oiio
    except ImportError as exc:  # pragma: no cover - a declared dependency
        raise ImportError("reading and writing images needs OpenImageIO: "
                          "pip install openimageio") from exc
    return oiio


def _exr_spec(oiio, names, formats, hw):
    spec = oiio.ImageSpec(hw[1], hw[0], len(names), "float")
    spec.channelnames = tuple(names)
    spec.channelformats = tuple(oiio.TypeDesc(f) for f in formats)
    spec.alpha_channel = -1
    if names[:4] == ["R", "G", "B", "A"]:
        spec.alpha_channel = 3
    return spec


def _write_atomic(oiio, path, spec, pixels):
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}{path.suffix}")
    out = oiio.ImageOutput.create(str(tmp))
    if out is None:
        raise OSError(f"{path}: cannot create image writer: {oiio.geterror()}")
    try:
        try:
            if not out.open(str(tmp), spec) or not out.write_image(pixels):
                raise OSError(f"{path}: write failed: {out.geterror()}")
        finally:
            out.close()
        os.replace(tmp, path)
    except BaseException:
        try:
            tmp.unlink()
        except OSError:
            pass
        raise
