"""Reading one EXR file for read_gbuffer: its parts (single- or multi-part), every channel by
its full name ('Layer.Pass.C', the part's name put in front where the channel lacks it), header
attributes by name, and each part's pixels read once, on demand, as float32."""

from __future__ import annotations

import errno
from typing import Any
from pathlib import Path

import numpy as np

from .oiio_files import _oiio


def _one_line(text, default="unknown error"):
    """OpenImageIO's (often repeated, multi-line) error text on one line."""
    lines = []
    for line in str(text or "").splitlines():
        line = line.strip()
        if line and line not in lines:
            lines.append(line)
    return "; ".join(lines) or default


class _ExrFile:
    """The parts of an EXR file, its channels by full name, and pixels read on demand."""

    def __init__(self, path):
        self.path = path
        oiio = self.oiio = _oiio()
        p = Path(path)
        if not p.exists():
            raise FileNotFoundError(errno.ENOENT, "no such EXR file", str(path))
        if not p.is_file():
            raise ValueError(f"{path}: not a file")
        oiio.geterror()  # drop errors left by earlier calls
        inp = oiio.ImageInput.open(str(p))
        if inp is None:
            raise ValueError(f"{path}: not a readable EXR file: "
                             f"{_one_line(oiio.geterror(), 'unknown format')}")
        self.inp = inp
        try:
            if inp.format_name() != "openexr":
                raise ValueError(f"{path}: not an EXR file (OpenImageIO reads it as "
                                 f"{inp.format_name()!r})")
            self.specs: list[Any] = []
            while inp.seek_subimage(len(self.specs), 0):
                self.specs.append(inp.spec().copy())
            if not self.specs:
                raise ValueError(f"{path}: no image parts: {_one_line(inp.geterror())}")
        except BaseException:
            self.close()
            raise
        multipart = len(self.specs) > 1
        self.channels: dict[str, tuple[int, int]] = {}  # full name -> (part, channel index)
        for part, spec in enumerate(self.specs):
            part_name = spec.getattribute("name") if multipart else None
            for c, ch in enumerate(spec.channelnames):
                full = ch
                if part_name and not ch.startswith(part_name + "."):
                    full = f"{part_name}.{ch}"
                self.channels.setdefault(full, (part, c))
        self._pixels = {}

    def close(self):
        if self.inp is not None:
            self.inp.close()
            self.inp = None

    def part_label(self, part):
        name = self.specs[part].getattribute("name")
        return f"part {part}" + (f" ({name})" if name else "")

    def plane(self, full):
        part, c = self.channels[full]
        if part not in self._pixels:
            spec = self.specs[part]
            if spec.deep:
                raise ValueError(f"{self.path}: {self.part_label(part)} holds deep data, "
                                 "which read_gbuffer does not read")
            self.oiio.geterror()
            px = self.inp.read_image(part, 0, 0, spec.nchannels, "float")
            if px is None:
                raise ValueError(f"{self.path}: cannot read the pixels of "
                                 f"{self.part_label(part)} (truncated or corrupt file?): "
                                 f"{_one_line(self.inp.geterror() or self.oiio.geterror())}")
            px = np.asarray(px, dtype=np.float32)
            if px.ndim == 2:
                px = px[..., None]
            self._pixels[part] = px
        return self._pixels[part][..., c]

    def window(self, full):
        s = self.specs[self.channels[full][0]]
        return (s.x, s.y, s.width, s.height)

    def attribute(self, name, parts):
        """A header attribute by case-insensitive name, looked up in `parts` first."""
        order = list(parts) + [p for p in range(len(self.specs)) if p not in parts]
        for part in order:
            for attr in self.specs[part].extra_attribs:
                if attr.name.lower() == name.lower():
                    return attr.value
        return None
