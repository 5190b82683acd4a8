//! Disparity error metrics over pixels with ground truth (truth is NaN where there is none).

/// Errors of one estimate against ground truth.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Metrics {
    /// Pixels with ground truth that were scored.
    pub pixels: usize,
    /// Mean |estimate − truth|, px.
    pub epe: f64,
    /// % of scored pixels with error > 3 px.
    pub bad3: f64,
    /// KITTI D1: % with error > 3 px and > 5 % of the true disparity.
    pub d1: f64,
}

impl Metrics {
    /// Scores `estimate` against `truth` wherever `truth` is finite and positive.
    pub fn compute(estimate: &[f32], truth: &[f32]) -> Metrics {
        assert_eq!(estimate.len(), truth.len(), "estimate and truth have one size");
        let (mut pixels, mut sum, mut bad3, mut d1) = (0usize, 0.0f64, 0usize, 0usize);
        for (&e, &t) in estimate.iter().zip(truth) {
            if !(t.is_finite() && t > 0.0) {
                continue;
            }
            let err = (e as f64 - t as f64).abs();
            pixels += 1;
            sum += err;
            bad3 += usize::from(err > 3.0);
            d1 += usize::from(err > 3.0 && err > 0.05 * t as f64);
        }
        let pct = |n: usize| 100.0 * n as f64 / pixels.max(1) as f64;
        Metrics { pixels, epe: sum / pixels.max(1) as f64, bad3: pct(bad3), d1: pct(d1) }
    }
}
