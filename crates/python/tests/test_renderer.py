"""The renderer's state, statistics, threads and errors."""

import os
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
import sortfirst as sf


def ball(n=48, dtype=np.uint8):
    z, y, x = np.meshgrid(*[np.linspace(-1, 1, n)] * 3, indexing="ij")
    return (255 * np.clip(1 - (x**2 + y**2 + z**2), 0, 1)).astype(dtype)


def test_a_new_transfer_function_classifies_the_same_bricks():
    vol = sf.Volume(ball())
    r = sf.Renderer(vol, tf="grey-ramp", units=2)
    before = r.prepare_stats
    assert before["classifications"] == 1 and before["brick_ms"] > 0
    grey = r.render(size=(64, 64))
    r.tf = sf.TransferFunction.from_preset("cloud")
    after = r.prepare_stats
    assert after["classifications"] == 2, "set tf classifies again"
    assert after["brick_ms"] == before["brick_ms"], "and does not brick again"
    cloud = r.render(size=(64, 64))
    assert not np.array_equal(grey, cloud)
    assert r.tf.name == "cloud"
    assert np.array_equal(cloud, sf.Renderer(vol, tf="cloud", units=2).render(size=(64, 64)))


def test_transfer_functions_from_dicts_lists_and_files(tmp_path):
    ramp = {"Name": "ramp", "ColorSpace": "RGB", "RGBPoints": [0, 0, 0, 0, 255, 1, 0.5, 0.2], "Points": [30, 0, 0.5, 0, 255, 0.6, 0.5, 0]}
    by_dict = sf.TransferFunction.from_dict(ramp)
    by_lists = sf.TransferFunction.from_points(ramp["RGBPoints"], ramp["Points"], name="ramp")
    path = tmp_path / "ramp.json"
    path.write_text(__import__("json").dumps([ramp]))
    by_file = sf.TransferFunction.from_file(path)
    assert by_dict == by_lists == by_file and by_dict.points == ramp["Points"]
    vol = sf.Volume(ball())
    images = [sf.Renderer(vol, tf=t).render(size=(40, 40)) for t in (ramp, by_lists, str(path))]
    assert all(np.array_equal(images[0], im) for im in images)
    r = sf.Renderer(vol)
    r.tf = ramp
    assert np.array_equal(r.render(size=(40, 40)), images[0])
    with pytest.raises(ValueError, match="RGBPoints"):
        sf.Renderer(vol, tf={"Points": [0, 0, 0.5, 0]})


def test_last_stats_has_stages_and_units():
    r = sf.Renderer(sf.Volume(ball()), units=3)
    assert r.last_stats is None
    r.render(size=(90, 60))
    s = r.last_stats
    assert s["distribution"] == "sort-first" and s["wall_ms"] > 0
    assert [st["name"] for st in s["stages"]] == ["balance", "render", "gather"]
    assert all(len(st["unit_ms"]) == 3 for st in s["stages"])
    assert len(s["units"]) == 3 and {"render_ms", "bricks_needed", "samples"} <= set(s["units"][0])
    assert sum(u["samples"] for u in s["units"]) > 0
    assert s["prepare"]["classifications"] == 1
    one = sf.Renderer(sf.Volume(ball()))
    one.render(size=(32, 32))
    assert one.last_stats["distribution"] == "one process" and len(one.last_stats["units"]) == 1


def test_camera_moves_and_round_trips():
    r = sf.Renderer(sf.Volume(ball()))
    cam = r.default_camera()
    d = cam.to_dict()
    assert sf.Camera.from_dict(d) == cam
    moved = sf.Camera.from_dict(d).azimuth(90).elevation(10).zoom(1.5)
    assert moved != cam and abs(moved.distance - cam.distance) < 1e-3
    assert not np.array_equal(r.render(camera=cam, size=(48, 48)), r.render(camera=moved, size=(48, 48)))
    assert np.array_equal(r.render(camera=cam, size=(48, 48)), r.render(camera=d, size=(48, 48)))


def test_settings_change_between_frames():
    r = sf.Renderer(sf.Volume(ball()), tf="mri-brain")
    plain = r.render(size=(48, 48))
    r.shade = True
    r.background = (1.0, 1.0, 1.0)
    lit = r.render(size=(48, 48))
    assert r.shade and r.background == (1.0, 1.0, 1.0)
    assert np.array_equal(lit, sf.Renderer(sf.Volume(ball()), tf="mri-brain", shade=True, background=(1, 1, 1)).render(size=(48, 48)))
    assert not np.array_equal(plain, lit)


def test_two_threads_render_at_once():
    """While one thread is inside a render, the other thread runs Python code: the GIL is
    released. With the GIL held through the render, no tick would fall inside it."""
    arr = ball(96)
    slow = sf.Renderer(sf.Volume(arr), tf="cloud", ert=1.0, sample_distance=0.03, culling=False)
    span = {}

    def render():
        span["start"] = time.perf_counter()
        span["image"] = slow.render(size=(320, 320))
        span["end"] = time.perf_counter()

    t = threading.Thread(target=render)
    ticks = []
    t.start()
    while t.is_alive():
        ticks.append(time.perf_counter())
        time.sleep(0.001)
    t.join()
    duration = span["end"] - span["start"]
    assert duration > 0.1, f"the render took {duration * 1e3:.0f} ms: too short to tell"
    inside = [x for x in ticks if span["start"] + 0.05 < x < span["end"] - 0.005]
    assert len(inside) > 10, f"{len(inside)} ticks of the main thread inside a {duration * 1e3:.0f} ms render"

    # Two renderers in two threads give the images each gives alone.
    vols = [sf.Volume(ball(40)), sf.Volume(ball(40, np.uint16) * 200)]
    renderers = [sf.Renderer(vols[0], units=2), sf.Renderer(vols[1], tf=sf.TransferFunction.from_preset("grey-ramp").rescaled((0, 255), (0, 51000)))]
    alone = [r.render(size=(64, 64)) for r in renderers]
    together = [None, None]
    threads = [threading.Thread(target=lambda i=i: together.__setitem__(i, renderers[i].render(size=(64, 64)))) for i in range(2)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    assert all(np.array_equal(a, b) for a, b in zip(alone, together))


def raises(exc, match, f):
    with pytest.raises(exc, match=match):
        f()


def test_bad_input_raises_with_a_clear_message(tmp_path):
    vol = sf.Volume(ball(16))
    r = sf.Renderer(vol)
    raises(ValueError, r"dtype float64 is not supported; use uint8, uint16, int16 or float32", lambda: sf.Volume(np.zeros((4, 4, 4))))
    raises(ValueError, r"needs a 3-D array, this one has shape \[4, 4\]", lambda: sf.Volume(np.zeros((4, 4), np.uint8)))
    nan = np.zeros((4, 5, 6), np.float32)
    nan[2, 3, 4] = np.nan
    raises(ValueError, r"1 samples are NaN or infinite \(the first at x=4, y=3, z=2\)", lambda: sf.Volume(nan))
    raises(ValueError, r'axes "yxz": use one of zyx, xyz', lambda: sf.Volume(ball(8), axes="yxz"))
    raises(ValueError, r"spacing", lambda: sf.Volume(ball(8), spacing=(1, 0, 1)))
    raises(ValueError, r"focal_point.*must differ from .position", lambda: r.render(camera={"position": [1, 1, 1], "focal_point": [1, 1, 1], "view_up": [0, 0, 1]}))
    raises(ValueError, r"missing field `focal_point`", lambda: r.render(camera={"position": [1, 1, 1], "view_up": [0, 0, 1]}))
    raises(ValueError, r"camera: expected a Camera or a dict", lambda: r.render(camera=[1, 2, 3]))
    raises(ValueError, r"size \(0, 10\)", lambda: r.render(size=(0, 10)))
    raises(ValueError, r'tf "bone": no such file, and not a built-in preset \(built-ins: ct-bone', lambda: sf.Renderer(vol, tf="bone"))
    raises(ValueError, r"built-in", lambda: sf.TransferFunction.from_preset("bone"))
    raises(ValueError, r'balance "fast": use one of cost, ray-length, performance, static', lambda: sf.Renderer(vol, units=2, balance="fast"))
    raises(ValueError, r"balance is for sort-first units", lambda: sf.Renderer(vol, units=2, distribution="sort-last", balance="cost"))
    raises(ValueError, r"shade is for ray casting", lambda: sf.Renderer(vol, distribution="shadows", shade=True))
    raises(ValueError, r"cluster \"mpi\"", lambda: sf.Renderer(vol, units=2, cluster="mpi"))
    raises(ValueError, r"ert 1.5: must be in \(0, 1\]", lambda: sf.Renderer(vol, ert=1.5))
    raises(ValueError, r'unit_memory "lots"', lambda: sf.Renderer(vol, units=2, unit_memory="lots"))
    raises(FileNotFoundError, r"missing.nii", lambda: sf.open(tmp_path / "missing.nii"))
    bad = tmp_path / "bad.nrrd"
    bad.write_bytes(b"NRRD0004\ntype: uint8\ndimension: 3\nsizes: 4 4 4\nencoding: raw\n\n\x00")
    raises(ValueError, r"bad.nrrd", lambda: sf.open(bad))


def test_the_memory_limit_raises_memory_error():
    code = (
        "import numpy as np, sortfirst as sf\n"
        "r = sf.Renderer(sf.Volume(np.zeros((8, 8, 8), np.uint8)))\n"
        "try:\n    r.render(size=(20000, 20000))\nexcept MemoryError as e:\n    print('MemoryError', e)\n"
    )
    env = dict(os.environ, SORTFIRST_MEMORY_LIMIT="64MiB")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("MemoryError") and "SORTFIRST_MEMORY_LIMIT" in out.stdout, out.stdout


def blobs(shape=(20, 26, 30)):
    """Two blobs off every axis of symmetry (z, y, x order), so a mirror shows."""
    z, y, x = np.meshgrid(*[np.arange(n, dtype=float) for n in shape], indexing="ij")
    f = 220 * np.exp(-((x - 10) ** 2 + (y - 11) ** 2 + (z - 8) ** 2) / 40) + 160 * np.exp(-((x - 21) ** 2 + (y - 19) ** 2 + (z - 12) ** 2) / 25)
    return np.clip(f, 0, 255).astype(np.uint8)


def test_world_space_shows_a_mirrored_array_as_its_affine_places_it():
    a = blobs()
    nx = a.shape[2]
    plain = sf.Volume(a)
    assert np.array_equal(plain.affine, np.eye(4)), "no affine: the grid's"
    flip = np.diag([-1.0, 1.0, 1.0, 1.0])
    flip[0, 3] = nx - 1
    mirrored = sf.Volume(np.ascontiguousarray(a[:, :, ::-1]), affine=flip)
    assert np.array_equal(mirrored.affine, flip)
    assert mirrored.bounds == plain.bounds
    camera = sf.Renderer(plain, tf="grey-ramp").default_camera()
    want = sf.Renderer(plain, tf="grey-ramp", ert=1.0).render(camera, size=(64, 52))
    assert want[..., 3].astype(bool).sum() > 300
    got = sf.Renderer(mirrored, tf="grey-ramp", ert=1.0).render(camera, size=(64, 52))
    assert np.abs(got.astype(int) - want).max() <= 1
    index = sf.Renderer(mirrored, tf="grey-ramp", ert=1.0, space="index").render(camera, size=(64, 52))
    assert np.abs(index.astype(int) - want).max() > 40, "index space shows the stored grid"
    with pytest.raises(ValueError, match="space"):
        sf.Renderer(plain, space="scanner")
    sheared = np.eye(4)
    sheared[0, 1] = 0.4
    with pytest.raises(ValueError, match="--space index|index"):
        sf.Renderer(sf.Volume(a, affine=sheared))
