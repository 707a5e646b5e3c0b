//! The real MRI head (MNI152 T1, 197×233×189 u8) rendered by the ray caster matches the
//! reference marcher. Needs `SORTFIRST_TEST_DATA` (CI sets it; `scripts/fetch-mri-head.sh`
//! fetches the file), hence ignored by a plain `cargo test`; `.ci/run` includes ignored tests.

use sortfirst_render::reference::{self, ReferenceParams};
use sortfirst_render::{render, Classifier, RenderParams, Shading, Visibility};
use sortfirst_scene::{Camera, TransferFunction};
use sortfirst_volume::{formats, BrickedVolume};
use std::path::{Path, PathBuf};

mod common;

fn head_path() -> PathBuf {
    let dir = std::env::var_os("SORTFIRST_TEST_DATA")
        .expect("SORTFIRST_TEST_DATA must name the folder holding mni152_t1_1mm.nii.gz");
    PathBuf::from(dir).join("mni152_t1_1mm.nii.gz")
}

#[test]
#[ignore = "needs SORTFIRST_TEST_DATA (the MRI head); .ci/run runs it"]
fn mri_head_matches_the_reference_marcher() {
    let vol = formats::read_volume(&head_path()).unwrap();
    assert_eq!(vol.dims(), [197, 233, 189]);
    let tf = TransferFunction::from_json_str(
        r#"{"RGBPoints":[0,0,0,0, 255,1,1,1],"Points":[0,0,0.5,0, 40,0,0.5,0, 255,0.8,0.5,0]}"#,
        None,
        Path::new("grey ramp"),
    )
    .unwrap();
    let (lo, hi) = vol.world_bounds();
    for (dir, shading) in [([0.0, 1.0, 0.0], None), ([0.8, 0.6, 0.5], Some(Shading::default()))] {
        let cam = Camera::looking_at_box(lo, hi, dir, [0.0, 0.0, 1.0], 30.0);
        let frame = cam.frame(160, 160);
        let want = reference::render(
            &vol,
            &tf,
            &frame,
            &ReferenceParams {
                sample_distance: 0.5,
                unit_distance: 1.0,
                ert_threshold: 0.99,
                shading,
                background: [0.0; 3],
                clip: Default::default(),
            },
        );
        common::save_png(&format!("mri-head-reference-{}", shading.is_some()), &want);
        let covered = want.pixels.iter().filter(|p| p[3] > 0.5).count();
        assert!(covered > 160 * 160 / 10, "the head must show ({covered} opaque pixels)");
        for brick in [17, 32] {
            let bv = BrickedVolume::from_volume(&vol, brick).unwrap();
            let cls = Classifier::new(&tf, vol.value_range(), vol.value_scale(), bv.mapping(), 0.5, 1.0);
            let vis = Visibility::classify(&bv, &cls);
            assert!(vis.n_nonempty() < bv.bricks().len(), "the air around the head is culled");
            let params = RenderParams { ert_threshold: 0.99, shading, ..Default::default() };
            let got = render(&bv, &vis, &cls, &frame, &params).0;
            common::assert_close(&format!("mri-head-brick{brick}-shading-{}", shading.is_some()), &got, &want, 1);
        }
    }
}
