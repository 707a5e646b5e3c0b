//! The OME-Zarr v0.5 `multiscales` metadata of a store's root group, written so that napari
//! (napari-ome-zarr), Neuroglancer and zarr-python see the levels as one image pyramid, and
//! read back from OME-Zarr images other tools wrote.
//!
//! Axes are `z`, `y`, `x` (type `space`, unit `millimeter` for a volume whose file placed it in
//! the scanner's frame: its header's affine is in RAS millimetres; no unit otherwise, since a
//! raw volume's spacing has none), the arrays' `dimension_names` the same. Each dataset has one `scale` (the level's spacing) and one
//! `translation` (its origin: the position of sample 0), so voxel centres of every level line
//! up in the volume's grid coordinates; the file's affine, when it has one, stays in the
//! sortfirst attributes (OME-Zarr 0.5 has no rotation).

use crate::error::StoreError;
use serde_json::{json, Map, Value};
use sortfirst_volume::VolumeHeader;
use std::path::Path;

/// The OME-Zarr version written.
pub const OME_VERSION: &str = "0.5";

/// The `attributes.ome` object of a store whose levels have `headers` (finest first), stored
/// in arrays named `0`, `1`, ….
pub fn multiscales(name: &str, headers: &[VolumeHeader]) -> Value {
    let zyx = |v: [f32; 3]| json!([v[2], v[1], v[0]]);
    let datasets: Vec<Value> = headers
        .iter()
        .enumerate()
        .map(|(level, h)| {
            json!({
                "path": level.to_string(),
                "coordinateTransformations": [
                    {"type": "scale", "scale": zyx(h.spacing)},
                    {"type": "translation", "translation": zyx(h.origin)},
                ],
            })
        })
        .collect();
    let mm = headers.first().is_some_and(|h| h.affine.is_some());
    let axes: Vec<Value> = ["z", "y", "x"]
        .iter()
        .map(|n| {
            if mm {
                json!({"name": n, "type": "space", "unit": "millimeter"})
            } else {
                json!({"name": n, "type": "space"})
            }
        })
        .collect();
    json!({
        "version": OME_VERSION,
        "multiscales": [{
            "name": name,
            "axes": axes,
            "datasets": datasets,
            "type": "mean",
            "metadata": {"description": "each level the mean of 2x2x2 blocks of the one before, rounded", "method": "sortfirst convert"},
        }],
    })
}

/// One level of an OME-Zarr image: its array's path under the group, and its spacing and
/// origin, x first.
#[derive(Clone, Debug, PartialEq)]
pub struct Dataset {
    pub path: String,
    pub spacing: [f32; 3],
    pub origin: [f32; 3],
}

/// The levels of the first multiscale image in the group attributes `attributes` (written at
/// `group`), finest first. Only 3-D images with axes `z`, `y`, `x` (all `space`) are read, and
/// transformations `scale` then optionally `translation` (also at the multiscale's level, which
/// applies after the dataset's).
pub fn datasets(group: &Path, attributes: &Map<String, Value>) -> Result<Vec<Dataset>, StoreError> {
    let err = |field: &str, why: String| {
        let field = if field.is_empty() { "ome".to_string() } else { format!("ome.{field}") };
        StoreError::metadata(group, &field, why)
    };
    let ome = attributes.get("ome").ok_or_else(|| err("", "no OME-Zarr attributes".into()))?;
    let ms = ome
        .get("multiscales")
        .and_then(Value::as_array)
        .and_then(|m| m.first())
        .ok_or_else(|| err("multiscales", "missing, or no image in it".into()))?;
    let axes: Option<Vec<(&str, &str)>> = ms.get("axes").and_then(Value::as_array).map(|a| {
        a.iter()
            .map(|x| {
                let s = |k| x.get(k).and_then(Value::as_str).unwrap_or("");
                (s("name"), s("type"))
            })
            .collect()
    });
    if axes.as_deref() != Some(&[("z", "space"), ("y", "space"), ("x", "space")][..]) {
        return Err(err(
            "multiscales[0].axes",
            format!("{axes:?}: only 3-D images with axes z, y, x of type space are read (one channel, no time axis)"),
        ));
    }
    let global = transforms(ms, "multiscales[0]").map_err(|(f, w)| err(&f, w))?;
    let list = ms
        .get("datasets")
        .and_then(Value::as_array)
        .filter(|d| !d.is_empty())
        .ok_or_else(|| err("multiscales[0].datasets", "missing or empty".into()))?;
    list.iter()
        .enumerate()
        .map(|(i, d)| {
            let field = format!("multiscales[0].datasets[{i}]");
            let path = d
                .get("path")
                .and_then(Value::as_str)
                .filter(|p| !p.is_empty() && !p.split('/').any(|s| s == ".." || s.is_empty()))
                .ok_or_else(|| err(&format!("{field}.path"), "missing, empty or leaving the group".into()))?;
            let (scale, translation) = transforms(d, &field).map_err(|(f, w)| err(&f, w))?;
            let scale = scale.ok_or_else(|| err(&format!("{field}.coordinateTransformations"), "no scale".into()))?;
            let (gs, gt) = (global.0.unwrap_or([1.0; 3]), global.1.unwrap_or([0.0; 3]));
            let t = translation.unwrap_or([0.0; 3]);
            // zyx → xyz, the global transformations after the dataset's.
            let spacing = std::array::from_fn(|a| (scale[2 - a] * gs[2 - a]) as f32);
            let origin = std::array::from_fn(|a| (t[2 - a] * gs[2 - a] + gt[2 - a]) as f32);
            Ok(Dataset { path: path.to_string(), spacing, origin })
        })
        .collect()
}

type Zyx = Option<[f64; 3]>;

/// The `scale` and `translation` of `node`'s `coordinateTransformations` (both optional).
fn transforms(node: &Value, field: &str) -> Result<(Zyx, Zyx), (String, String)> {
    let field = format!("{field}.coordinateTransformations");
    let Some(list) = node.get("coordinateTransformations") else { return Ok((None, None)) };
    let list = list.as_array().ok_or_else(|| (field.clone(), "not a list".to_string()))?;
    let (mut scale, mut translation) = (None, None);
    for (i, t) in list.iter().enumerate() {
        let kind = t.get("type").and_then(Value::as_str).unwrap_or("");
        let values = |key: &str| -> Result<[f64; 3], (String, String)> {
            let v: Option<Vec<f64>> =
                t.get(key).and_then(Value::as_array).map(|a| a.iter().filter_map(Value::as_f64).collect());
            match v.as_deref() {
                Some(&[z, y, x]) if [z, y, x].iter().all(|v| v.is_finite()) => Ok([z, y, x]),
                _ => Err((format!("{field}[{i}].{key}"), "not three finite numbers (z, y, x)".to_string())),
            }
        };
        match kind {
            "scale" => {
                let s = values("scale")?;
                if s.iter().any(|&v| v <= 0.0) {
                    return Err((format!("{field}[{i}].scale"), format!("{s:?}: every scale must be positive")));
                }
                scale = Some(s);
            }
            "translation" => translation = Some(values("translation")?),
            "identity" => {}
            other => {
                return Err((format!("{field}[{i}].type"), format!("`{other}`: only scale and translation are read")))
            }
        }
    }
    Ok((scale, translation))
}

#[cfg(test)]
mod tests {
    use super::*;
    use sortfirst_volume::ScalarType;

    #[test]
    fn written_multiscales_read_back() {
        let h0 = VolumeHeader {
            dims: [8, 6, 4],
            spacing: [1.0, 2.0, 0.5],
            origin: [5.0, 0.0, -1.0],
            scalar_type: ScalarType::U8,
            value_scale: Default::default(),
            affine: None,
        };
        let h1 = crate::pyramid::coarser_header(&h0);
        let v = multiscales("head", &[h0.clone(), h1.clone()]);
        let attrs = Map::from_iter([("ome".to_string(), v.clone())]);
        let d = datasets(Path::new("s"), &attrs).unwrap();
        assert_eq!(d[0], Dataset { path: "0".into(), spacing: h0.spacing, origin: h0.origin });
        assert_eq!(d[1], Dataset { path: "1".into(), spacing: h1.spacing, origin: h1.origin });
        let units = |v: &Value| {
            v["multiscales"][0]["axes"].as_array().unwrap().iter().map(|a| a["unit"].clone()).collect::<Vec<_>>()
        };
        assert_eq!(units(&v), vec![Value::Null; 3], "no unit without a placement in the scanner's frame");
        let placed = VolumeHeader { affine: Some(sortfirst_volume::Affine::axis_aligned(h0.spacing, h0.origin)), ..h0 };
        let v = multiscales("head", &[placed.clone(), crate::pyramid::coarser_header(&placed)]);
        assert_eq!(units(&v), vec![json!("millimeter"); 3]);
    }

    #[test]
    fn unreadable_images_name_the_field() {
        let attrs = |v: Value| Map::from_iter([("ome".to_string(), v)]);
        let field = |v: Value| match datasets(Path::new("s"), &attrs(v)) {
            Err(StoreError::Metadata { field, .. }) => field,
            other => panic!("{other:?}"),
        };
        let axes =
            json!([{"name": "z", "type": "space"}, {"name": "y", "type": "space"}, {"name": "x", "type": "space"}]);
        assert_eq!(field(json!({})), "ome.multiscales");
        let c_axes =
            json!([{"name": "c", "type": "channel"}, {"name": "y", "type": "space"}, {"name": "x", "type": "space"}]);
        assert_eq!(field(json!({"multiscales": [{"axes": c_axes, "datasets": []}]})), "ome.multiscales[0].axes");
        let d = json!([{"path": "../x", "coordinateTransformations": [{"type": "scale", "scale": [1, 1, 1]}]}]);
        assert_eq!(
            field(json!({"multiscales": [{"axes": axes, "datasets": d}]})),
            "ome.multiscales[0].datasets[0].path"
        );
        let d = json!([{"path": "0", "coordinateTransformations": [{"type": "scale", "scale": [1, 0, 1]}]}]);
        assert_eq!(
            field(json!({"multiscales": [{"axes": axes, "datasets": d}]})),
            "ome.multiscales[0].datasets[0].coordinateTransformations[0].scale"
        );
    }
}
