"""The package's images against the command line's PNGs, bit for bit, and the invariants of
volumes given as arrays."""

import json

import numpy as np
import pytest
import sortfirst as sf

from conftest import read_png_rgb, write_nrrd

CAMERA = {"position": [150.0, -90.0, 70.0], "focal_point": [32.0, 28.0, 24.0], "view_up": [0.0, 0.0, 1.0], "view_angle": 30.0}


def cli_render(cli, tmp_path, volume, *flags, size=(96, 80), camera=CAMERA):
    cam = tmp_path / "camera.json"
    cam.write_text(json.dumps(camera))
    out = tmp_path / "cli.png"
    cli("render", volume, "--camera", cam, "--size", f"{size[0]}x{size[1]}", "-o", out, *flags)
    return read_png_rgb(out)


@pytest.mark.parametrize(
    "kwargs, flags",
    [
        ({}, ["--tf", "grey-ramp"]),
        ({"tf": "ct-bone", "shade": True, "background": (0.2, 0.3, 0.4)}, ["--tf", "ct-bone", "--shade", "--background", "0.2,0.3,0.4"]),
        ({"units": 4}, ["--tf", "grey-ramp", "--units", "4"]),
        ({"units": 3, "cluster": "sequential", "balance": "static"}, ["--tf", "grey-ramp", "--units", "3", "--cluster", "sequential", "--balance", "static"]),
        ({"units": 2, "distribution": "sort-last", "ert": 1.0}, ["--tf", "grey-ramp", "--units", "2", "--distribution", "sort-last", "--ert", "1"]),
        ({"units": 2, "distribution": "shadows"}, ["--tf", "grey-ramp", "--units", "2", "--shadows"]),
    ],
    ids=["one-process", "shaded-background", "sort-first", "sequential-static", "sort-last", "shadows"],
)
def test_image_equals_the_command_line(cli, phantom, tmp_path, kwargs, flags):
    expected = cli_render(cli, tmp_path, phantom, *flags)
    r = sf.Renderer(sf.open(phantom), **kwargs)
    img = r.render(camera=CAMERA, size=(96, 80))
    assert img.shape == (80, 96, 4) and img.dtype == np.uint8
    assert np.array_equal(img[..., :3], expected)
    assert img[..., :3].std() > 0, "the image shows the volume"


def test_default_camera_equals_the_command_line_default(cli, phantom, tmp_path):
    out = tmp_path / "default.png"
    cli("render", phantom, "--tf", "grey-ramp", "--size", "64x64", "-o", out)
    img = sf.Renderer(sf.open(phantom), tf="grey-ramp").render(size=(64, 64))
    assert np.array_equal(img[..., :3], read_png_rgb(out))


def test_brick_store_equals_the_command_line(cli, phantom, tmp_path):
    store = tmp_path / "phantom.zarr"
    cli("convert", phantom, "-o", store)
    expected = cli_render(cli, tmp_path, store, "--tf", "grey-ramp", "--units", "2", "--unit-memory", "64KiB")
    vol = sf.open(store)
    assert vol.is_store
    img = sf.Renderer(vol, units=2, unit_memory="64KiB").render(camera=CAMERA, size=(96, 80))
    assert np.array_equal(img[..., :3], expected)


def test_levels_of_detail_equal_the_command_line(cli, phantom, tmp_path):
    store = tmp_path / "phantom.zarr"
    cli("convert", phantom, "-o", store, "--brick-size", "8")
    args = ("--tf", "grey-ramp", "--units", "2", "--unit-memory", "1MiB")
    finest = cli_render(cli, tmp_path, store, *args)
    coarse = cli_render(cli, tmp_path, store, *args, "--lod-error", "4")
    r = sf.Renderer(sf.open(store), units=2, unit_memory="1MiB")
    assert r.lod_error == 0
    r.lod_error = 4
    img = r.render(camera=CAMERA, size=(96, 80))
    assert np.array_equal(img[..., :3], coarse)
    assert not np.array_equal(coarse, finest), "coarse levels change the image"
    with pytest.raises(ValueError, match="lod_error"):
        r.lod_error = -1


def anisotropic_volume():
    rng = np.random.default_rng(7)
    z, y, x = np.meshgrid(np.linspace(-1, 1, 24), np.linspace(-1, 1, 30), np.linspace(-1, 1, 36), indexing="ij")
    blob = 255 * np.exp(-3 * (x**2 + 2 * y**2 + 0.5 * z**2)) + rng.normal(0, 4, x.shape)
    return np.clip(blob, 0, 255).astype(np.uint8)  # (z, y, x)


def test_array_equals_the_same_volume_from_a_file(tmp_path):
    arr = anisotropic_volume()
    spacing_xyz = (1.0, 1.5, 2.0)
    path = tmp_path / "blob.nrrd"
    write_nrrd(path, arr, spacing_xyz)
    from_file = sf.open(path)
    from_array = sf.Volume(arr, spacing=spacing_xyz[::-1])
    assert from_file.dims == from_array.dims == (36, 30, 24)
    assert from_file.spacing == from_array.spacing
    assert np.array_equal(from_file.to_numpy(), arr)
    cam = sf.Renderer(from_array).default_camera().azimuth(20)
    a = sf.Renderer(from_file, units=2).render(camera=cam, size=(80, 64))
    b = sf.Renderer(from_array, units=2).render(camera=cam, size=(80, 64))
    assert np.array_equal(a, b)


def test_xyz_and_zyx_axes_give_the_same_image():
    zyx = anisotropic_volume()
    xyz = zyx.transpose(2, 1, 0)  # nibabel's order: [x, y, z]
    a = sf.Volume(zyx, spacing=(2.0, 1.5, 1.0), origin=(-5.0, 3.0, 1.0), axes="zyx")
    b = sf.Volume(xyz, spacing=(1.0, 1.5, 2.0), origin=(1.0, 3.0, -5.0), axes="xyz")
    c = sf.Volume(np.asfortranarray(xyz), spacing=(1.0, 1.5, 2.0), origin=(1.0, 3.0, -5.0), axes="xyz")
    assert a.dims == b.dims == c.dims == (36, 30, 24)
    assert a.spacing == b.spacing == (1.0, 1.5, 2.0) and a.origin == b.origin == (1.0, 3.0, -5.0)
    r = sf.Renderer(a)
    cam = r.default_camera()
    img = r.render(camera=cam, size=(64, 64))
    assert np.array_equal(img, sf.Renderer(b).render(camera=cam, size=(64, 64)))
    assert np.array_equal(img, sf.Renderer(c).render(camera=cam, size=(64, 64)))
    # A transposed array read as if it were zyx is another volume: the test can fail.
    wrong = sf.Volume(np.ascontiguousarray(xyz), spacing=(2.0, 1.5, 1.0))
    assert not np.array_equal(img, sf.Renderer(wrong).render(camera=cam, size=(64, 64)))


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16, np.int16, np.float32])
def test_every_scalar_type_equals_its_file(tmp_path, dtype):
    arr = anisotropic_volume().astype(dtype)
    if dtype == np.int16:
        arr = arr - 100
    path = tmp_path / "v.nrrd"
    write_nrrd(path, arr, (1.0, 1.0, 1.0))
    tf = sf.TransferFunction.from_points([float(arr.min()), 0, 0, 0, float(arr.max()), 1, 1, 1], [float(arr.min()), 0, 0.5, 0, float(arr.max()), 0.8, 0.5, 0])
    a = sf.Renderer(sf.open(path), tf=tf).render(size=(48, 48))
    b = sf.Renderer(sf.Volume(arr), tf=tf).render(size=(48, 48))
    assert np.array_equal(a, b) and a[..., 3].max() > 0


def test_an_array_in_x_fastest_order_is_read_in_place():
    """The Volume keeps the caller's array (no copy) and a Renderer bricks it as it is then;
    an array in another memory order is copied when the Volume is made."""
    ball = anisotropic_volume()
    zyx = np.zeros_like(ball)
    in_place = sf.Volume(zyx)  # C-ordered (z, y, x): x fastest
    zyx[:] = ball
    want = sf.Renderer(sf.Volume(ball)).render(size=(48, 48))
    assert np.array_equal(sf.Renderer(in_place).render(size=(48, 48)), want)
    xyz = np.zeros_like(ball.transpose(2, 1, 0), order="F")  # (x, y, z), x fastest
    in_place = sf.Volume(xyz, axes="xyz")
    xyz[:] = ball.transpose(2, 1, 0)
    assert np.array_equal(sf.Renderer(in_place).render(size=(48, 48)), want)
    copied_src = np.zeros(ball.transpose(2, 1, 0).shape, np.uint8, order="C")  # (x, y, z), z fastest
    copied = sf.Volume(copied_src, axes="xyz")
    copied_src[:] = ball.transpose(2, 1, 0)
    assert sf.Renderer(copied).render(size=(48, 48))[..., 3].max() == 0, "a copy of the zeros"
    assert np.array_equal(in_place.to_numpy(), ball) and in_place.to_numpy() is not xyz


def test_an_array_that_changed_shape_is_refused():
    arr = anisotropic_volume()
    vol = sf.Volume(arr)
    arr.shape = (arr.shape[0] * 2, arr.shape[1] // 2, arr.shape[2])
    with pytest.raises(ValueError, match="shape or memory layout changed since the Volume was made"):
        sf.Renderer(vol)
