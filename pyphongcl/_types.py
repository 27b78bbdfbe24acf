"""Argument types Shader's methods share, named once for their annotations (mypy and the API
reference read them): what a G-buffer, queue, wait list and tile argument may be."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Optional, Union

import pyopencl as cl

from .gbuffer import GBuffer
from .passes.upload import DeviceGBuffer

#: a G-buffer to shade: a host GBuffer (uploaded first) or one already on the device
GBufferArg = Union[GBuffer, DeviceGBuffer]
#: queue=: the queue to enqueue on (None: the Shader's)
Queue = Optional[cl.CommandQueue]
#: wait_for=: events the work waits for (None: none)
Events = Optional[Sequence[cl.Event]]
#: tile=: a square tile's side, or (width, height), in pixels (pyphongcl.culling.tile_shape)
Tile = Union[int, Sequence[int]]
