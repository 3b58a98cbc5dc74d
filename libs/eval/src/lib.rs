//! Evaluation as the paper and its peers report it (the protocol of the SCARED peers):
//! depth errors in mm with the GT capped to (1e-3, 150] mm, metric or per-frame
//! median-scaled; poses after SE(3) or Sim(3) alignment (ATE RMSE, RTE, RRE of consecutive
//! motions); clouds by their distance to the true surface, with and without rigid ICP.
//! Pure computation; `metriscope eval` reads bags and writes tables, JSON and plots.

pub mod cloud;
pub mod depth;
pub mod poses;

/// NumPy's median: the mean of the two middle values for an even count. `None` if empty.
pub fn median(values: &mut [f64]) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    values.sort_by(|a, b| a.total_cmp(b));
    let n = values.len();
    Some(if n % 2 == 1 {
        values[n / 2]
    } else {
        0.5 * (values[n / 2 - 1] + values[n / 2])
    })
}
