//! Means and 95% confidence intervals over the seeds of an experiment.

use std::collections::BTreeMap;

use serde::Serialize;

/// Values summarised.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Summary {
    /// How many values.
    pub count: usize,
    /// Their mean.
    pub mean: f64,
    /// Half the width of the 95% confidence interval of the mean (Student's t); `None` for
    /// fewer than two values.
    pub ci95: Option<f64>,
    /// The smallest.
    pub min: f64,
    /// The largest.
    pub max: f64,
}

impl Summary {
    /// The summary of `values` (all zero when there are none).
    pub fn of(values: &[f64]) -> Summary {
        let count = values.len();
        if count == 0 {
            return Summary {
                count,
                mean: 0.0,
                ci95: None,
                min: 0.0,
                max: 0.0,
            };
        }
        let mean = values.iter().sum::<f64>() / count as f64;
        let ci95 = (count >= 2).then(|| {
            let variance = values.iter().map(|value| (value - mean).powi(2)).sum::<f64>() / (count - 1) as f64;
            student_t_975(count - 1) * (variance / count as f64).sqrt()
        });
        Summary {
            count,
            mean,
            ci95,
            min: values.iter().copied().fold(f64::INFINITY, f64::min),
            max: values.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        }
    }

    /// `12.3 ± 4.5`, or `12.3` without an interval; `digits` after the point.
    pub fn display(&self, digits: usize) -> String {
        match self.ci95 {
            Some(half) => format!("{:.digits$} ± {half:.digits$}", self.mean),
            None => format!("{:.digits$}", self.mean),
        }
    }
}

/// The 97.5% quantile of Student's t distribution with `degrees` degrees of freedom: a two-sided
/// 95% interval is the mean ± this many standard errors. Exact to three decimals up to 30
/// degrees; beyond, the nearest tabulated value at or below (the interval errs wide).
pub fn student_t_975(degrees: usize) -> f64 {
    const TABLE: [f64; 30] = [
        12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160, 2.145, 2.131,
        2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048, 2.045, 2.042,
    ];
    match degrees {
        0 => f64::INFINITY,
        1..=30 => TABLE[degrees - 1],
        31..=39 => 2.042,
        40..=59 => 2.021,
        60..=119 => 2.000,
        120..=999 => 1.980,
        _ => 1.962,
    }
}

/// The paired differences `arm - baseline` over the keys (seeds) both have, in key order: the
/// keys and the differences. A key only one side has (a run that failed) is left out.
pub fn paired_differences(baseline: &BTreeMap<u64, f64>, arm: &BTreeMap<u64, f64>) -> (Vec<u64>, Vec<f64>) {
    arm.iter()
        .filter_map(|(key, value)| baseline.get(key).map(|base| (*key, value - base)))
        .unzip()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mean_and_interval_of_known_values() {
        // Mean 5, sample standard deviation 2.138..., standard error 0.7559, t(7) 2.365.
        let summary = Summary::of(&[2.0, 4.0, 4.0, 4.0, 5.0, 5.0, 7.0, 9.0]);
        assert_eq!(summary.count, 8);
        assert!((summary.mean - 5.0).abs() < 1e-12);
        let expected = 2.365 * (32.0_f64 / 7.0 / 8.0).sqrt();
        assert!((summary.ci95.unwrap() - expected).abs() < 1e-9, "{:?}", summary.ci95);
        assert_eq!((summary.min, summary.max), (2.0, 9.0));
        assert_eq!(summary.display(1), format!("5.0 ± {expected:.1}"));
    }

    #[test]
    fn one_value_has_no_interval_and_none_is_zero() {
        let one = Summary::of(&[3.0]);
        assert_eq!((one.mean, one.ci95), (3.0, None));
        assert_eq!(one.display(0), "3");
        let none = Summary::of(&[]);
        assert_eq!((none.count, none.mean, none.ci95), (0, 0.0, None));
    }

    #[test]
    fn paired_differences_take_the_keys_both_have() {
        let baseline = BTreeMap::from([(1, 3.0), (2, 5.0), (3, 4.0), (5, 1.0)]);
        let arm = BTreeMap::from([(1, 1.0), (2, 2.0), (3, 2.0), (4, 7.0)]);
        assert_eq!(
            paired_differences(&baseline, &arm),
            (vec![1, 2, 3], vec![-2.0, -3.0, -2.0])
        );
        assert_eq!(paired_differences(&baseline, &BTreeMap::new()), (vec![], vec![]));
    }

    #[test]
    fn equal_values_have_a_zero_interval() {
        assert_eq!(Summary::of(&[4.0; 10]).ci95, Some(0.0));
    }

    #[test]
    fn t_quantiles_fall_toward_the_normal() {
        assert_eq!(student_t_975(9), 2.262);
        let mut previous = f64::INFINITY;
        for degrees in 1..2000 {
            let t = student_t_975(degrees);
            assert!(t <= previous && t >= 1.96, "{degrees}: {t}");
            previous = t;
        }
    }
}
