"""Sort-first parallel direct volume rendering: numpy volumes in, RGBA8 images out.

>>> import numpy as np, sortfirst as sf
>>> vol = sf.Volume(np.random.default_rng(0).integers(0, 255, (32, 32, 32), dtype=np.uint8))
>>> r = sf.Renderer(vol, tf="grey-ramp", units=2)
>>> r.render(size=(64, 48)).shape
(48, 64, 4)

- ``Volume(array, spacing, origin, axes)`` wraps a 3-D uint8/uint16/int16/float32 array;
  ``open(path)`` reads any volume file or brick store the ``sortfirst`` command line reads.
- ``Renderer(volume, tf, units=..., cluster=..., distribution=..., balance=..., shade=...)``
  bricks the volume once; ``render(camera, size)`` returns a ``(height, width, 4)`` uint8
  array, the pixels of ``sortfirst render``'s PNG; setting ``tf`` classifies the same bricks
  again; ``last_stats`` holds the last frame's stages and per-unit records.
- ``TransferFunction`` (built-in presets, ParaView preset files, node lists) and ``Camera``
  (VTK's camera and moves) are the command line's ``--tf`` and ``--camera``.

Errors are ``ValueError`` (arguments), ``OSError`` (files) and ``MemoryError`` (the memory
limit, ``SORTFIRST_MEMORY_LIMIT``), with the library's message.
"""

from ._native import Camera, Renderer, TransferFunction, Volume, __version__, open, time_points

__all__ = ["Camera", "Renderer", "TransferFunction", "Volume", "open", "time_points", "__version__"]
