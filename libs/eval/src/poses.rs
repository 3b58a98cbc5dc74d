//! Trajectory metrics: Umeyama alignment (SE(3) or Sim(3)), ATE RMSE, and RTE / RRE as the
//! mean translation / rotation error of consecutive relative motions (TUM RPE, Δ = 1).

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, Vector3};
use serde::Serialize;

/// How the estimate is aligned to the ground truth before ATE.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Alignment {
    /// Rotation + translation (metric estimates).
    Se3,
    /// Rotation + translation + scale (up-to-scale estimates).
    Sim3,
}

/// s·R·p + t.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Similarity {
    pub rotation: Rotation3<f64>,
    pub translation: Vector3<f64>,
    pub scale: f64,
}

impl Similarity {
    pub fn apply(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.rotation * p * self.scale + self.translation
    }
}

/// Why poses cannot be evaluated.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PoseError {
    #[error("need at least {need} matched poses, have {have}")]
    TooFew { need: usize, have: usize },
    #[error("the estimated positions are degenerate (all equal): cannot align")]
    Degenerate,
}

/// Umeyama (1991): the similarity (or rigid motion) that best maps `src` onto `dst`.
pub fn umeyama(
    src: &[Vector3<f64>],
    dst: &[Vector3<f64>],
    with_scale: bool,
) -> Result<Similarity, PoseError> {
    let n = src.len();
    if n < 3 || dst.len() != n {
        return Err(PoseError::TooFew {
            need: 3,
            have: n.min(dst.len()),
        });
    }
    let nf = n as f64;
    let mu_s = src.iter().sum::<Vector3<f64>>() / nf;
    let mu_d = dst.iter().sum::<Vector3<f64>>() / nf;
    let mut sigma = Matrix3::zeros();
    let mut var_s = 0.0;
    for (s, d) in src.iter().zip(dst) {
        let (a, b) = (s - mu_s, d - mu_d);
        sigma += b * a.transpose();
        var_s += a.norm_squared();
    }
    sigma /= nf;
    var_s /= nf;
    if var_s <= 1e-300 {
        return Err(PoseError::Degenerate);
    }
    let svd = sigma.svd(true, true);
    let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
        return Err(PoseError::Degenerate);
    };
    let mut s_mat = Matrix3::identity();
    if (u.determinant() * v_t.determinant()) < 0.0 {
        s_mat[(2, 2)] = -1.0;
    }
    let r = u * s_mat * v_t;
    let scale = if with_scale {
        let d = svd.singular_values;
        (d[0] * s_mat[(0, 0)] + d[1] * s_mat[(1, 1)] + d[2] * s_mat[(2, 2)]) / var_s
    } else {
        1.0
    };
    let rotation = Rotation3::from_matrix_unchecked(r);
    let translation = mu_d - rotation * mu_s * scale;
    Ok(Similarity {
        rotation,
        translation,
        scale,
    })
}

/// Pose metrics.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PoseErrors {
    pub alignment: Alignment,
    pub matched: usize,
    /// ATE RMSE after alignment, metres.
    pub ate_rmse_m: f64,
    /// Mean consecutive relative translation error, metres (estimate scaled by `scale`).
    pub rte_m: f64,
    /// Mean consecutive relative rotation error, radians.
    pub rre_rad: f64,
    /// Scale of the alignment (1 for SE(3)).
    pub scale: f64,
    /// Length of the GT path, metres.
    pub path_length_m: f64,
}

/// Rotation angle of a rotation matrix, as atan2(‖skew part‖, tr − 1) (AF-SfMLearner's
/// form): unlike arccos((tr − 1)/2) it stays accurate for small angles.
pub fn rotation_angle(r: &Rotation3<f64>) -> f64 {
    let m = r.matrix();
    let v = Vector3::new(
        m[(2, 1)] - m[(1, 2)],
        m[(0, 2)] - m[(2, 0)],
        m[(1, 0)] - m[(0, 1)],
    );
    v.norm().atan2(m.trace() - 1.0)
}

/// Evaluates estimated camera poses against GT poses (same order, matched by stamp).
pub fn evaluate(
    est: &[Isometry3<f64>],
    gt: &[Isometry3<f64>],
    alignment: Alignment,
) -> Result<(PoseErrors, Similarity), PoseError> {
    let n = est.len().min(gt.len());
    if n < 3 {
        return Err(PoseError::TooFew { need: 3, have: n });
    }
    let p: Vec<Vector3<f64>> = est[..n].iter().map(|x| x.translation.vector).collect();
    let g: Vec<Vector3<f64>> = gt[..n].iter().map(|x| x.translation.vector).collect();
    let sim = umeyama(&p, &g, alignment == Alignment::Sim3)?;
    let ate = (p
        .iter()
        .zip(&g)
        .map(|(a, b)| (sim.apply(a) - b).norm_squared())
        .sum::<f64>()
        / n as f64)
        .sqrt();
    let (mut rte, mut rre) = (0.0, 0.0);
    for i in 0..n - 1 {
        let dg = gt[i].inverse() * gt[i + 1];
        let de = est[i].inverse() * est[i + 1];
        let de = Isometry3::from_parts(
            Translation3::from(de.translation.vector * sim.scale),
            de.rotation,
        );
        let err = dg.inverse() * de;
        rte += err.translation.vector.norm();
        rre += rotation_angle(&err.rotation.to_rotation_matrix());
    }
    let path = g.windows(2).map(|w| (w[1] - w[0]).norm()).sum();
    Ok((
        PoseErrors {
            alignment,
            matched: n,
            ate_rmse_m: ate,
            rte_m: rte / (n - 1) as f64,
            rre_rad: rre / (n - 1) as f64,
            scale: sim.scale,
            path_length_m: path,
        },
        sim,
    ))
}
