//! Reading a pose given on the command line: a JSON file or inline JSON, as R and t or as
//! OpenCV's rvec and tvec.

use anyhow::Context;
use glam::DVec3;
use photopose_render::pose::Isometry3;
use serde::Deserialize;

#[derive(Deserialize)]
#[serde(untagged, deny_unknown_fields)]
enum PoseInput {
    Rt {
        #[serde(rename = "R")]
        r: [f64; 9],
        t: [f64; 3],
    },
    Rvec {
        rvec: [f64; 3],
        tvec: [f64; 3],
    },
}

/// Parse a pose argument (a path, or inline JSON starting with `{`).
pub fn read_pose(arg: &str) -> anyhow::Result<Isometry3> {
    let (text, what) = if arg.trim_start().starts_with('{') {
        (arg.to_string(), "--pose".to_string())
    } else {
        (std::fs::read_to_string(arg).with_context(|| format!("{arg}: cannot read pose"))?, arg.to_string())
    };
    let p: PoseInput = serde_json::from_str(&text).with_context(|| {
        format!("{what}: expected {{\"R\": [9 numbers], \"t\": [3 numbers]}} or {{\"rvec\": [3], \"tvec\": [3]}}")
    })?;
    let (t, field) = match &p {
        PoseInput::Rt { t, .. } => (t, "t"),
        PoseInput::Rvec { tvec, .. } => (tvec, "tvec"),
    };
    anyhow::ensure!(t.iter().all(|v| v.is_finite()), "{what}: field `{field}` {t:?} is not finite");
    if let PoseInput::Rvec { rvec, .. } = &p {
        // The angle is |rvec| radians; beyond a few turns the value carries no precision.
        let angle = rvec.iter().map(|v| v * v).sum::<f64>().sqrt();
        anyhow::ensure!(
            rvec.iter().all(|v| v.is_finite()) && angle <= 1e3,
            "{what}: field `rvec` {rvec:?} must be finite with a length (the angle, radians) of at most 1000"
        );
    }
    Ok(match p {
        PoseInput::Rt { r, t } => {
            // Within 1e-3 per entry of a rotation (values printed to a few digits, as BOP
            // stores them) R is re-orthonormalised; beyond, refused.
            let q = photopose_refine::bop::rotation_from_bop(
                std::path::Path::new(&what),
                "field `R`",
                &r,
                photopose_refine::bop::ORTHONORMAL_TOLERANCE,
            )?;
            Isometry3::new(q, DVec3::from_array(t))
        }
        PoseInput::Rvec { rvec, tvec } => Isometry3::from_rvec_tvec(DVec3::from_array(rvec), DVec3::from_array(tvec)),
    })
}
