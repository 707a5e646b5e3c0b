"""Shows sortfirst frames in napari: the volume is rendered by sortfirst's units and napari
displays the RGBA image; dragging the sliders orbits the camera.

    python examples/python/napari_view.py head.nii.gz [--units 4]

Needs `pip install "napari[all]"` (not installed by CI). napari's own 3-D view would render
the volume itself; here napari only shows sortfirst's images, as a viewer would on a cluster.
"""

import argparse

import sortfirst as sf


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("volume")
    p.add_argument("--tf", default="mri-brain")
    p.add_argument("--units", type=int, default=2)
    p.add_argument("--size", type=int, default=640)
    args = p.parse_args()

    import napari
    from magicgui import magicgui

    r = sf.Renderer(sf.open(args.volume), tf=args.tf, units=args.units, shade=True)
    home = r.default_camera().to_dict()

    def frame(azimuth=0.0, elevation=0.0, zoom=1.0):
        cam = sf.Camera.from_dict(home).azimuth(azimuth).elevation(elevation).zoom(zoom)
        return r.render(camera=cam, size=(args.size, args.size))

    viewer = napari.Viewer(title="sortfirst")
    layer = viewer.add_image(frame(), rgb=True, name="sortfirst")

    @magicgui(
        auto_call=True,
        azimuth={"widget_type": "FloatSlider", "min": -180, "max": 180},
        elevation={"widget_type": "FloatSlider", "min": -89, "max": 89},
        zoom={"widget_type": "FloatSlider", "min": 0.5, "max": 4.0},
        preset={"choices": sf.TransferFunction.presets()},
    )
    def camera(azimuth: float = 0.0, elevation: float = 0.0, zoom: float = 1.0, preset: str = args.tf):
        if r.tf.name != preset:
            r.tf = preset
        layer.data = frame(azimuth, elevation, zoom)
        viewer.status = f"{r.last_stats['wall_ms']:.1f} ms on {r.units} unit(s)"

    viewer.window.add_dock_widget(camera, area="right")
    napari.run()


if __name__ == "__main__":
    main()
