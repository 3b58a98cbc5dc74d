//! Kinematic stereo on a rendered textured plane: the scale comes back from a known
//! motion (and from its matched pixels, which `frame_matches` gives), follows the motion's length (it is read from the kinematics, not assumed),
//! and there is none without parallax.

use ddso_scale::kinematic_stereo::{
    MatchMiss, PixelMatch, PixelTally, ScaleModel, StereoConfig, StereoImage, frame_matches,
    frame_matches_or_miss, frame_scale, frame_scale_or_miss, scale_at_median, scale_over_frame,
};
use nalgebra::{Isometry3, Rotation3, Translation3, UnitQuaternion, Vector3};

mod common;
use common::{H, Plane, W, camera};

/// Frame t at the origin and frame j moved by `offset` (m) and turned by 20 mrad:
/// frame t's image and true depth, frame j's image, and the motion t → j.
fn pair(offset: Vector3<f64>) -> (StereoImage, Vec<f32>, StereoImage, Isometry3<f64>) {
    let (cam, plane) = (camera(), Plane::new());
    let (rgb_t, depth) = plane.render(&cam, &Isometry3::identity());
    let turn = UnitQuaternion::from_rotation_matrix(&Rotation3::from_euler_angles(0.0, 0.02, 0.0));
    let pose_j = Isometry3::from_parts(Translation3::from(offset), turn);
    let (rgb_j, _) = plane.render(&cam, &pose_j);
    let image = |rgb: &[u8]| StereoImage::from_rgb8(rgb, W, H, 245, 2).expect("an RGB8 image");
    (image(&rgb_t), depth, image(&rgb_j), pose_j.inverse())
}

/// Relative depth in a unit of 1/40 m: the scale to recover is 1/40.
const UNIT: f64 = 1.0 / 40.0;

fn relative(depth: &[f32]) -> Vec<f32> {
    depth
        .iter()
        .map(|&z| (f64::from(z) / UNIT) as f32)
        .collect()
}

#[test]
fn the_scale_comes_back_from_a_known_motion() {
    let cam = camera();
    let (t, depth, j, motion) = pair(Vector3::new(0.003, 0.001, 0.001));
    let cfg = StereoConfig::default();
    let est = frame_scale(&cam, &t, &relative(&depth), &j, &motion, None, &cfg)
        .expect("valid input")
        .expect("a scale");
    // The search's 1 % grid is refined by a parabola, and each pixel's match is a
    // median over hundreds: well under 1 %.
    assert!(
        (est.scale / UNIT - 1.0).abs() < 0.01,
        "scale {} for {UNIT} ({} pixels)",
        est.scale,
        est.pixels
    );
    assert!(est.pixels >= cfg.min_pixels);
    // With a prior 20 % off the coarse pass is skipped, and the answer is the same.
    let with_prior = frame_scale(
        &cam,
        &t,
        &relative(&depth),
        &j,
        &motion,
        Some(UNIT * 1.2),
        &cfg,
    )
    .expect("valid input")
    .expect("a scale");
    assert!((with_prior.scale / UNIT - 1.0).abs() < 0.01);

    // The matched pixels behind it: on the stride's grid, each at its own relative depth
    // and near the true scale, and the shipped model through them, read over the frame,
    // is the frame's scale, bit for bit (with the line model, the line at the median).
    let rel = relative(&depth);
    let (matched, m) = frame_matches(&cam, &t, &rel, &j, &motion, None, &cfg)
        .expect("valid input")
        .expect("matches");
    assert_eq!(Some(m), ddso_scale::median_depth(&rel));
    assert_eq!(matched.len(), est.pixels);
    for p in &matched {
        assert_eq!((p.u - cfg.patch_radius) % cfg.stride, 0, "{p:?}");
        assert_eq!((p.v - cfg.patch_radius) % cfg.stride, 0, "{p:?}");
        assert_eq!(p.relative_depth, f64::from(rel[p.v * W + p.u]));
        // One pixel's match: the 1 % grid refined, a few percent at worst.
        assert!((p.scale / UNIT - 1.0).abs() < 0.05, "{p:?}");
    }
    let pairs: Vec<(f64, f64)> = matched
        .iter()
        .map(|p| (p.relative_depth, p.scale))
        .collect();
    assert_eq!(
        scale_over_frame(&matched, &rel, W, cfg.scale_model, cfg.position_ridge),
        Some(est.scale)
    );
    let line = StereoConfig {
        scale_model: ScaleModel::Line,
        ..cfg.clone()
    };
    let est_line = frame_scale(&cam, &t, &rel, &j, &motion, None, &line)
        .expect("valid input")
        .expect("a scale");
    assert_eq!(scale_at_median(&pairs, m).0, est_line.scale);
    // The plane's relief is right, so every model reads the same scale: within the 1 %
    // the test asks of the line.
    assert!((est_line.scale / UNIT - 1.0).abs() < 0.01);
}

/// A relief error that varies across the image (relative depth off by e^(0.2 x), x = −1
/// at the left edge, 1 at the right: a wall's tilt misjudged), with the matched pixels
/// nine times as dense on the left half as on the right (texture is not even). The line
/// model reads about the matched pixels' mean x, −0.4 here, so about 8 % low; the
/// quadratic model has the tilt, and its ridge (0.01 per pixel against the matched
/// pixels' spread of x, variance about 0.12) shrinks the tilt by about 8 %, which at the
/// median (x ≈ 0 against a mean of −0.4) is 0.6 %; the matches carry ±2 % of noise,
/// 0.06 % over their 600. So: the quadratic within 1 %, the line more than 4 % off.
#[test]
fn a_relief_error_across_the_image_is_read_with_the_image_position() {
    let (w, h) = (W, H);
    let unit = 0.02;
    let x_of = |u: usize| (u as f64 - w as f64 / 2.0) / (w as f64 / 2.0);
    // Relative depth varies down the image (so it does not stand in for x).
    let depth: Vec<f32> = (0..h)
        .flat_map(|v| (0..w).map(move |_| (2.0 + v as f64 / h as f64) as f32))
        .collect();
    let scale_at = |u: usize| unit * (0.2 * x_of(u)).exp();
    let mut matched = Vec::new();
    for v in (4..h - 4).step_by(4) {
        for u in (4..w - 4).step_by(4) {
            if u < w / 2 || (u % 12 == 4 && v % 12 == 4) {
                matched.push(PixelMatch {
                    u,
                    v,
                    relative_depth: f64::from(depth[v * w + u]),
                    // Matching noise, −2 … +2 % in steps of 1 % (deterministic): without
                    // it the outlier pass would take the ridge's small systematic
                    // residuals, largest on the sparse right half, for false matches.
                    scale: scale_at(u) * (0.01 * (((u * 7 + v * 13) % 5) as f64 - 2.0)).exp(),
                });
            }
        }
    }
    // The frame's true scale over the same pixels `scale_over_frame` reads (every other
    // one both ways): median metric / median relative depth.
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let (mut metric, mut rel) = (Vec::new(), Vec::new());
    for v in (0..h).step_by(2) {
        for u in (0..w).step_by(2) {
            let d = f64::from(depth[v * w + u]);
            metric.push(scale_at(u) * d);
            rel.push(d);
        }
    }
    let truth = median(metric) / median(rel);
    let read =
        |model| scale_over_frame(&matched, &depth, w, model, 0.01).expect("a scale") / truth - 1.0;
    let (line, quadratic) = (read(ScaleModel::Line), read(ScaleModel::Quadratic));
    assert!(quadratic.abs() < 0.01, "quadratic {quadratic:+.4}");
    assert!(line < -0.04, "line {line:+.4}");
    // Too few matches to fit the terms: none.
    assert_eq!(
        scale_over_frame(&matched[..20], &depth, w, ScaleModel::Quadratic, 0.01),
        None
    );
}

#[test]
fn the_scale_follows_the_kinematic_translation() {
    // The kinematics say the scope moved 10 % less than it did: the point at scale c
    // must then lie 10 % nearer to land where it is seen, so c reads 10 % low.
    let cam = camera();
    let (t, depth, j, motion) = pair(Vector3::new(0.003, 0.001, 0.001));
    let short = Isometry3::from_parts(
        Translation3::from(motion.translation.vector * 0.9),
        motion.rotation,
    );
    let est = frame_scale(
        &cam,
        &t,
        &relative(&depth),
        &j,
        &short,
        None,
        &StereoConfig::default(),
    )
    .expect("valid input")
    .expect("a scale");
    assert!(
        (est.scale / (0.9 * UNIT) - 1.0).abs() < 0.02,
        "scale {} for {}",
        est.scale,
        0.9 * UNIT
    );
}

#[test]
fn no_parallax_gives_no_scale_and_bad_input_is_named() {
    let cam = camera();
    // A pure turn moves every pixel alike whatever its depth.
    let (t, depth, j, motion) = pair(Vector3::zeros());
    let est = frame_scale(
        &cam,
        &t,
        &relative(&depth),
        &j,
        &motion,
        None,
        &StereoConfig::default(),
    )
    .expect("valid input");
    assert!(est.is_none(), "a scale without parallax: {est:?}");

    let err = StereoImage::from_rgb8(&[0; 10], W, H, 245, 2).expect_err("a short image");
    assert!(err.to_string().contains("160×128"), "{err}");
    let err = frame_scale(
        &cam,
        &t,
        &relative(&depth)[..100],
        &j,
        &motion,
        None,
        &StereoConfig::default(),
    )
    .expect_err("a short depth");
    assert!(err.to_string().contains("depth has 100 pixels"), "{err}");
    let err = frame_scale(
        &cam,
        &t,
        &relative(&depth),
        &j,
        &motion,
        None,
        &StereoConfig {
            patch_radius: 64,
            ..StereoConfig::default()
        },
    )
    .expect_err("a patch larger than the image");
    assert!(err.to_string().contains("radius 64"), "{err}");
}

/// The pixels a sweep at `stride` tries: every `stride`-th from the patch radius to the
/// patch radius before the edge, in each direction.
fn grid_pixels(cfg: &StereoConfig, stride: usize) -> usize {
    let r = cfg.patch_radius;
    (W - 2 * r).div_ceil(stride) * (H - 2 * r).div_ceil(stride)
}

#[test]
fn a_failed_match_says_which_test_its_pixels_failed() {
    let cam = camera();
    let cfg = StereoConfig::default();
    let (t, depth, j, motion) = pair(Vector3::new(0.003, 0.001, 0.001));
    let rel = relative(&depth);
    // A match: the tally counts every pixel of the grid once, the matched ones as many
    // as were returned.
    let found = frame_matches_or_miss(&cam, &t, &rel, &j, &motion, None, &cfg)
        .expect("valid input")
        .expect("matches");
    assert_eq!(found.tally.matched, found.matched.len());
    assert_eq!(found.tally.tried(), grid_pixels(&cfg, cfg.stride));
    assert_eq!(Some(found.median_depth), ddso_scale::median_depth(&rel));
    assert_eq!(
        frame_scale_or_miss(&cam, &t, &rel, &j, &motion, None, &cfg)
            .expect("valid input")
            .ok(),
        frame_scale(&cam, &t, &rel, &j, &motion, None, &cfg).expect("valid input")
    );

    // A pure turn: no pixel's landing moves with its scale. Without a prior the coarse
    // pass fails, with one the search; every pixel (the plane is textured all over)
    // fails on parallax, but for those near the edge whose patch the turn's 3 px move
    // takes out of the reference image at every scale.
    let (t0, depth0, j0, turn) = pair(Vector3::zeros());
    let rel0 = relative(&depth0);
    let miss = |prior: Option<f64>| {
        frame_scale_or_miss(&cam, &t0, &rel0, &j0, &turn, prior, &cfg)
            .expect("valid input")
            .expect_err("no parallax, no scale")
    };
    let no_parallax = |tally: &PixelTally, stride: usize| {
        assert_eq!(tally.matched, 0, "{tally:?}");
        assert_eq!(tally.tried(), grid_pixels(&cfg, stride), "{tally:?}");
        assert_eq!(
            tally.no_parallax + tally.out_of_view,
            tally.tried(),
            "{tally:?}"
        );
        assert!(
            tally.no_parallax * 5 >= tally.tried() * 4,
            "most pixels fail on parallax: {tally:?}"
        );
    };
    match miss(None) {
        MatchMiss::Coarse(tally) => no_parallax(&tally, cfg.coarse_stride),
        other => panic!("the coarse pass should fail: {other:?}"),
    }
    match miss(Some(UNIT)) {
        MatchMiss::TooFewPixels(tally) => no_parallax(&tally, cfg.stride),
        other => panic!("the search should fail: {other:?}"),
    }

    // A flat grey image fails every pixel on texture, a saturated one on glare, a depth
    // without one valid pixel before any matching.
    for (grey, flat) in [(128u8, true), (250, false)] {
        let plain =
            StereoImage::from_rgb8(&vec![grey; W * H * 3], W, H, 245, 2).expect("an RGB8 image");
        match frame_scale_or_miss(&cam, &plain, &rel, &j, &motion, Some(UNIT), &cfg)
            .expect("valid input")
        {
            Err(MatchMiss::TooFewPixels(tally)) => {
                let expected = PixelTally {
                    flat: if flat { tally.tried() } else { 0 },
                    glare: if flat { 0 } else { tally.tried() },
                    ..PixelTally::default()
                };
                assert_eq!(tally, expected, "grey level {grey}");
            }
            other => panic!("grey level {grey}: {other:?}"),
        }
    }
    assert_eq!(
        frame_scale_or_miss(&cam, &t, &vec![f32::NAN; W * H], &j, &motion, None, &cfg)
            .expect("valid input"),
        Err(MatchMiss::NoDepth)
    );
}

#[test]
fn a_wrong_relief_gives_the_scale_at_the_median_depth() {
    // The relative depth with its relief halved (∝ √Z): each pixel's own scale Z/d
    // then grows with depth, and the frame's scale, median Z / median d, is the one at
    // the median relative depth. Within 1 %: the pixels' scales scatter by under 1 %
    // about the line when the relief is right (the test above).
    let cam = camera();
    let (t, depth, j, motion) = pair(Vector3::new(-0.003, 0.001, 0.001));
    let squashed: Vec<f32> = depth.iter().map(|&z| z.sqrt()).collect();
    let median = |v: &[f32]| {
        let mut v = v.to_vec();
        v.sort_by(f32::total_cmp);
        f64::from(v[v.len() / 2])
    };
    let truth = median(&depth) / median(&squashed);
    let est = frame_scale(
        &cam,
        &t,
        &squashed,
        &j,
        &motion,
        None,
        &StereoConfig {
            stride: 3,
            ..StereoConfig::default()
        },
    )
    .expect("valid input")
    .expect("a scale");
    assert!(
        (est.scale / truth - 1.0).abs() < 0.01,
        "scale {} for {truth}: {est:?}",
        est.scale
    );
    // Here the matched pixels lie mostly on the nearer part of the plane, so their own
    // median scale is low (by 8 % when this was written): the line is what carries it
    // to the median.
    assert!(
        est.median_ratio / truth < 0.96,
        "median ratio {} for {truth}",
        est.median_ratio
    );
    // c = Z/√Z = √Z = d: on log d the slope is 1 (1 − the relief's 0.5, over its 0.5).
    assert!(
        est.relief_slope > 0.7 && est.relief_slope < 1.3,
        "slope {}",
        est.relief_slope
    );
}
