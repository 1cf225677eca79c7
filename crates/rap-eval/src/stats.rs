//! Figures with error bars: the mean of a figure over runs with its 95 % confidence
//! interval (Student's t), and the same for paired differences (two strategies, or two
//! models, on the same tasks and trials). Pure arithmetic.

use serde::{Deserialize, Serialize};

/// A mean with its 95 % confidence interval.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Interval {
    /// The mean.
    pub mean: f64,
    /// Half the width of the 95 % interval; `None` with fewer than two values.
    pub half: Option<f64>,
    /// How many values.
    pub n: usize,
}

impl Interval {
    /// The lower end (the mean when there is no interval).
    pub fn low(&self) -> f64 {
        self.mean - self.half.unwrap_or(0.0)
    }

    /// The upper end.
    pub fn high(&self) -> f64 {
        self.mean + self.half.unwrap_or(0.0)
    }

    /// Whether the interval leaves out zero: for a difference, a sign the data support.
    pub fn excludes_zero(&self) -> bool {
        self.half.is_some() && (self.low() > 0.0 || self.high() < 0.0)
    }

    /// `2.00 ± 0.41` with the given decimals (`2.00` when there is no interval).
    pub fn show(&self, decimals: usize) -> String {
        match self.half {
            Some(h) => format!("{:.*} ± {:.*}", decimals, self.mean, decimals, h),
            None => format!("{:.*}", decimals, self.mean),
        }
    }
}

/// Student's t for a two-sided 95 % interval, by degrees of freedom (1-30; beyond, the
/// normal 1.96 is within 2 %).
fn t95(df: usize) -> f64 {
    const T: [f64; 30] = [
        12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160, 2.145,
        2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048,
        2.045, 2.042,
    ];
    match df {
        0 => f64::NAN,
        1..=30 => T[df - 1],
        31..=60 => 2.00,
        61..=120 => 1.98,
        _ => 1.96,
    }
}

/// The mean of the values with its 95 % t interval; `None` for no values.
pub fn mean_ci(values: &[f64]) -> Option<Interval> {
    let n = values.len();
    if n == 0 {
        return None;
    }
    let mean = values.iter().sum::<f64>() / n as f64;
    let half = (n >= 2).then(|| {
        let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
        t95(n - 1) * (var / n as f64).sqrt()
    });
    Some(Interval { mean, half, n })
}

/// The mean difference `b - a` over pairs with its 95 % interval (the paired t
/// interval); pairs where either side is missing are left out.
pub fn paired(pairs: &[(Option<f64>, Option<f64>)]) -> Option<Interval> {
    let diffs: Vec<f64> = pairs
        .iter()
        .filter_map(|(a, b)| Some(b.as_ref()? - a.as_ref()?))
        .collect();
    mean_ci(&diffs)
}
/// A 95 % Wilson score interval of a share of `n`.
pub fn wilson(hits: usize, n: usize) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let (z, nf) = (1.959_964, n as f64);
    let p = hits as f64 / nf;
    let centre = p + z * z / (2.0 * nf);
    let half = z * (p * (1.0 - p) / nf + z * z / (4.0 * nf * nf)).sqrt();
    let denom = 1.0 + z * z / nf;
    (
        ((centre - half) / denom).max(0.0),
        ((centre + half) / denom).min(1.0),
    )
}
