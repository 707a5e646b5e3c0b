"""Type stubs of the sortfirst package (the native module ``sortfirst._native``)."""

from os import PathLike
from typing import Any, Literal, Mapping, Optional, Sequence, Tuple, Union, final

import numpy as np
import numpy.typing as npt

__version__: str
__all__ = ["Camera", "Renderer", "TransferFunction", "Volume", "open", "time_points", "__version__"]

_StrPath = Union[str, PathLike[str]]
_Vec3 = Tuple[float, float, float]
_CameraLike = Union["Camera", Mapping[str, Any]]
_TransferFunctionLike = Union["TransferFunction", str, PathLike[str], Mapping[str, Any]]

@final
class Volume:
    """A volume: samples on a regular grid, with spacing and origin in world units."""

    def __new__(
        cls,
        array: npt.ArrayLike,
        spacing: _Vec3 = (1.0, 1.0, 1.0),
        origin: _Vec3 = (0.0, 0.0, 0.0),
        axes: Literal["zyx", "xyz"] = "zyx",
        affine: Optional[npt.ArrayLike] = None,
    ) -> Volume:
        """A volume from a 3-D uint8, uint16, int16 or float32 array whose axes are ``axes``
        (first to last: "zyx", numpy's order with x fastest, or "xyz", nibabel's); ``spacing``
        and ``origin`` in the same order. ``affine`` (4x4) places it in the world (RAS): it
        maps the index ``(i, j, k)`` along x, y, z to world whatever ``axes`` says, as
        nibabel's ``img.affine``. NaN or infinite samples raise ``ValueError``."""
    @property
    def dims(self) -> Tuple[int, int, int]:
        """Samples along x, y, z."""
    @property
    def shape(self) -> Tuple[int, int, int]:
        """``(z, y, x)``: the shape of ``to_numpy()``."""
    @property
    def spacing(self) -> Tuple[float, float, float]:
        """World distance between samples along x, y, z."""
    @property
    def origin(self) -> Tuple[float, float, float]:
        """World position of sample (0, 0, 0), in x, y, z."""
    @property
    def affine(self) -> npt.NDArray[np.float64]:
        """The 4x4 index-to-world affine (RAS) as nibabel's ``img.affine``: the file's (or
        the one given), else ``diag(spacing)`` with ``origin`` as translation."""
    @property
    def dtype(self) -> Literal["u8", "u16", "i16", "f32"]: ...
    @property
    def value_scale(self) -> Tuple[float, float]:
        """``(slope, intercept)`` from stored values to data units."""
    @property
    def is_store(self) -> bool:
        """Whether the samples are a brick store, read brick by brick."""
    @property
    def bounds(self) -> Tuple[_Vec3, _Vec3]:
        """The world box from the first to the last sample."""
    def to_numpy(self) -> np.ndarray:
        """The samples as a new ``(z, y, x)`` array (not for a brick store)."""

def open(path: _StrPath, time: Optional[int] = None, series: Optional[str] = None) -> Volume:
    """Opens a volume file (NIfTI-1/-2, .hdr/.img pairs, Analyze 7.5, NRRD, MetaImage, raw +
    sidecar), a DICOM series (a directory of slices, a DICOMDIR, one file) or a brick store;
    ``time`` picks one volume of a 4-D file, ``series`` one DICOM series (UID or number)."""

def time_points(path: _StrPath, series: Optional[str] = None) -> int:
    """How many volumes a file holds: 1, or the length of a 4-D series (1 for a DICOM
    series, which ``series`` picks and checks)."""

@final
class TransferFunction:
    """Colour and opacity nodes over data values, in ParaView's conventions."""

    @staticmethod
    def from_preset(name: str) -> TransferFunction:
        """A built-in preset (``TransferFunction.presets()``)."""
    @staticmethod
    def from_file(path: _StrPath, name: Optional[str] = None) -> TransferFunction:
        """The preset ``name`` (default: the first) of a ParaView preset JSON file."""
    @staticmethod
    def from_points(
        rgb_points: Sequence[float],
        points: Sequence[float],
        color_space: Literal["RGB", "HSV", "Lab", "Diverging"] = "RGB",
        name: str = "",
    ) -> TransferFunction:
        """ParaView's flat lists: ``x, r, g, b, ...`` and ``x, opacity, midpoint, sharpness, ...``."""
    @staticmethod
    def from_dict(value: Mapping[str, Any]) -> TransferFunction:
        """A preset as ParaView's JSON holds it: ``RGBPoints``, ``Points``, optional ``ColorSpace``, ``Name``."""
    @staticmethod
    def presets() -> list[str]: ...
    @property
    def name(self) -> str: ...
    @property
    def rgb_points(self) -> list[float]: ...
    @property
    def points(self) -> list[float]: ...
    @property
    def x_range(self) -> Tuple[float, float]: ...
    def rescaled(self, src: Tuple[float, float], dst: Tuple[float, float]) -> TransferFunction:
        """The same function with its nodes moved from the data range ``src`` to ``dst``."""

@final
class Camera:
    """VTK's camera: position, focal point, view up, vertical view angle (degrees)."""

    position: _Vec3
    focal_point: _Vec3
    view_up: _Vec3
    view_angle: float
    parallel_projection: bool
    parallel_scale: float
    def __new__(
        cls,
        position: _Vec3,
        focal_point: _Vec3,
        view_up: _Vec3 = (0.0, 0.0, 1.0),
        view_angle: float = 30.0,
        parallel_projection: bool = False,
        parallel_scale: float = 1.0,
    ) -> Camera: ...
    @staticmethod
    def from_dict(value: Mapping[str, Any]) -> Camera: ...
    @staticmethod
    def from_file(path: _StrPath) -> Camera: ...
    def to_dict(self) -> dict[str, Any]: ...
    def to_json(self) -> str: ...
    @property
    def distance(self) -> float: ...
    def azimuth(self, degrees: float) -> Camera: ...
    def elevation(self, degrees: float) -> Camera: ...
    def roll(self, degrees: float) -> Camera: ...
    def dolly(self, factor: float) -> Camera: ...
    def zoom(self, factor: float) -> Camera: ...
    def pan(self, dx: float, dy: float) -> Camera: ...

@final
class Renderer:
    """A volume bricked once, rendered for any camera and size."""

    tf: _TransferFunctionLike
    shade: bool
    ert: float
    background: _Vec3
    lod_error: float
    """Levels of detail of a multiscale store on sort-first units (pixels; 0: the finest level)."""
    def __new__(
        cls,
        volume: Volume,
        tf: Optional[_TransferFunctionLike] = None,
        *,
        units: int = 1,
        cluster: Literal["threads", "sequential"] = "threads",
        distribution: Optional[Literal["single", "sort-first", "sort-last", "shadows"]] = None,
        balance: Optional[Literal["cost", "ray-length", "performance", "static"]] = None,
        shade: bool = False,
        ert: Optional[float] = None,
        background: _Vec3 = (0.0, 0.0, 0.0),
        brick_size: int = 32,
        sample_distance: Optional[float] = None,
        unit_distance: Optional[float] = None,
        culling: bool = True,
        unit_memory: Optional[Union[int, str]] = None,
        space: Literal["world", "index"] = "world",
    ) -> Renderer: ...
    def render(self, camera: Optional[_CameraLike] = None, size: Tuple[int, int] = (512, 512)) -> npt.NDArray[np.uint8]:
        """A ``(height, width, 4)`` uint8 RGBA image of ``camera`` (default: ``default_camera()``)."""
    def default_camera(self) -> Camera: ...
    @property
    def distribution(self) -> str: ...
    @property
    def units(self) -> int: ...
    @property
    def prepare_stats(self) -> dict[str, Any]: ...
    @property
    def last_stats(self) -> Optional[dict[str, Any]]: ...
