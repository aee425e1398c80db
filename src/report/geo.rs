//! The report as GeoJSON that QGIS opens directly: manholes as points, segments as lines
//! from manhole to manhole, observations as points placed along their segment's line by
//! chainage (the pipe is taken as straight between manholes). Coordinates are the profile's
//! manhole `easting` / `northing`; the collection names `pipe.crs` in the `crs` member GDAL
//! and QGIS read. A manhole without coordinates gets a null geometry, and so do the
//! segments and observations that depend on it.

use super::model::{ManholePoint, Observation, Report, SegmentReport};
use geojson::{Feature, FeatureCollection, Geometry, JsonObject, JsonValue};
use serde_json::json;

fn xy(m: &ManholePoint) -> Option<[f64; 2]> {
    Some([m.easting?, m.northing?])
}

fn feature(geometry: Option<Geometry>, properties: JsonValue) -> Feature {
    Feature {
        bbox: None,
        geometry,
        id: None,
        properties: properties.as_object().cloned(),
        foreign_members: None,
    }
}

/// Where chainage `c_m` lies on the straight line between manholes `a` and `b`.
pub fn along(a: &ManholePoint, b: &ManholePoint, c_m: f64) -> Option<[f64; 2]> {
    let (pa, pb) = (xy(a)?, xy(b)?);
    let span = b.chainage_m - a.chainage_m;
    let f = if span.abs() < 1e-9 {
        0.0
    } else {
        ((c_m - a.chainage_m) / span).clamp(0.0, 1.0)
    };
    Some([pa[0] + f * (pb[0] - pa[0]), pa[1] + f * (pb[1] - pa[1])])
}

fn manhole(r: &Report, id: &str) -> Option<ManholePoint> {
    r.manholes.iter().find(|m| m.id == id).cloned()
}

fn segment_features(r: &Report, s: &SegmentReport, out: &mut Vec<Feature>) {
    let h = &s.header;
    let ends = manhole(r, &h.start_node).zip(manhole(r, &h.finish_node));
    let (lo, hi) = match &ends {
        Some((a, b)) if a.chainage_m <= b.chainage_m => (Some(a), Some(b)),
        Some((a, b)) => (Some(b), Some(a)),
        None => (None, None),
    };
    let line = lo
        .zip(hi)
        .and_then(|(a, b)| Some(Geometry::new_line_string([xy(a)?, xy(b)?])));
    out.push(feature(
        line,
        json!({
            "kind": "segment", "id": h.id, "upstream_manhole": h.upstream_manhole,
            "downstream_manhole": h.downstream_manhole, "start_node": h.start_node,
            "diameter_mm": h.diameter_mm, "material": h.material, "length_m": h.length_m,
            "length_surveyed_m": h.length_surveyed_m, "date": h.date,
        }),
    ));
    for o in &s.observations {
        let at = lo
            .zip(hi)
            .and_then(|(a, b)| along(a, b, o.chainage_m))
            .map(Geometry::new_point);
        out.push(feature(at, observation_properties(h.id.as_str(), o)));
    }
}

fn observation_properties(segment: &str, o: &Observation) -> JsonValue {
    json!({
        "kind": "observation", "segment": segment, "code": o.code, "name": o.name,
        "distance_m": (o.distance_m * 100.0).round() / 100.0, "chainage_m": o.chainage_m,
        "clock": o.clock_from, "at_joint": o.at_joint,
        "continuous": o.continuous.map(|c| c.code()), "intrusion_pct": o.intrusion_pct,
        "remark": o.remark, "video_time": o.video_hms(),
    })
}

/// The GeoJSON text of `report`, under the profile's `crs` (`EPSG:N`) when it names one.
pub fn write_geojson(r: &Report) -> String {
    let crs = r.crs.as_deref();
    let mut features: Vec<Feature> = r
        .manholes
        .iter()
        .map(|m| {
            feature(
                xy(m).map(Geometry::new_point),
                json!({"kind": "manhole", "id": m.id, "chainage_m": m.chainage_m,
                       "depth_m": m.depth_m}),
            )
        })
        .collect();
    for s in &r.segments {
        segment_features(r, s, &mut features);
    }
    let foreign_members = crs.and_then(|c| c.strip_prefix("EPSG:")).map(|code| {
        let mut o = JsonObject::new();
        o.insert(
            "crs".into(),
            json!({"type": "name", "properties": {"name": format!("urn:ogc:def:crs:EPSG::{code}")}}),
        );
        o
    });
    FeatureCollection {
        bbox: None,
        features,
        foreign_members,
    }
    .to_string()
}
