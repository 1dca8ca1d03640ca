//! Membership functions, with MATLAB's definitions to the edge cases (a degenerate triangle
//! [66 100 100] is 1 at 100 and 0 just above it; there are no shoulders).

/// A membership function of one variable.
#[derive(Clone, Debug, PartialEq)]
pub enum Membership {
    /// `trimf [a b c]`: 0 at a, 1 at b, 0 at c.
    Triangle { a: f64, b: f64, c: f64 },
    /// `trapmf [a b c d]`: 0 at a, 1 from b to c, 0 at d.
    Trapezoid { a: f64, b: f64, c: f64, d: f64 },
    /// `gaussmf [sigma c]`: exp(-(x - c)² / 2σ²).
    Gaussian { sigma: f64, c: f64 },
    /// `gbellmf [a b c]`: 1 / (1 + |(x - c) / a|^(2b)).
    Bell { a: f64, b: f64, c: f64 },
    /// `sigmf [a c]`: 1 / (1 + exp(-a (x - c))).
    Sigmoid { a: f64, c: f64 },
}

/// Why a membership function's parameters are not usable.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum MembershipError {
    /// The type is not one of trimf, trapmf, gaussmf, gbellmf, sigmf.
    UnknownType(String),
    /// The type takes another number of parameters.
    ParameterCount {
        /// The type.
        kind: &'static str,
        /// How many it takes.
        expected: usize,
        /// How many were given.
        found: usize,
    },
    /// A parameter is NaN or infinite.
    NotFinite,
    /// The points of a triangle or trapezoid are out of order, or a width is not positive.
    Shape(String),
}

impl std::fmt::Display for MembershipError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            MembershipError::UnknownType(kind) => write!(
                f,
                "unknown membership function '{kind}' (known: trimf, trapmf, gaussmf, gbellmf, sigmf)"
            ),
            MembershipError::ParameterCount { kind, expected, found } => {
                write!(f, "{kind} takes {expected} parameters, found {found}")
            }
            MembershipError::NotFinite => write!(f, "parameters must be finite numbers"),
            MembershipError::Shape(why) => write!(f, "{why}"),
        }
    }
}

impl std::error::Error for MembershipError {}

impl Membership {
    /// Builds one from its MATLAB type name and parameters, checking them.
    pub fn from_matlab(kind: &str, params: &[f64]) -> Result<Membership, MembershipError> {
        let expect = |kind: &'static str, expected: usize| {
            if params.len() == expected {
                Ok(())
            } else {
                Err(MembershipError::ParameterCount {
                    kind,
                    expected,
                    found: params.len(),
                })
            }
        };
        if params.iter().any(|p| !p.is_finite()) {
            return Err(MembershipError::NotFinite);
        }
        let membership = match kind {
            "trimf" => {
                expect("trimf", 3)?;
                if !(params[0] <= params[1] && params[1] <= params[2]) {
                    return Err(MembershipError::Shape(format!(
                        "trimf needs a <= b <= c, got {params:?}"
                    )));
                }
                Membership::Triangle {
                    a: params[0],
                    b: params[1],
                    c: params[2],
                }
            }
            "trapmf" => {
                expect("trapmf", 4)?;
                if !(params[0] <= params[1] && params[1] <= params[2] && params[2] <= params[3]) {
                    return Err(MembershipError::Shape(format!(
                        "trapmf needs a <= b <= c <= d, got {params:?}"
                    )));
                }
                Membership::Trapezoid {
                    a: params[0],
                    b: params[1],
                    c: params[2],
                    d: params[3],
                }
            }
            "gaussmf" => {
                expect("gaussmf", 2)?;
                if params[0] == 0.0 {
                    return Err(MembershipError::Shape("gaussmf needs sigma != 0".into()));
                }
                Membership::Gaussian {
                    sigma: params[0],
                    c: params[1],
                }
            }
            "gbellmf" => {
                expect("gbellmf", 3)?;
                if params[0] == 0.0 {
                    return Err(MembershipError::Shape("gbellmf needs a != 0".into()));
                }
                Membership::Bell {
                    a: params[0],
                    b: params[1],
                    c: params[2],
                }
            }
            "sigmf" => {
                expect("sigmf", 2)?;
                Membership::Sigmoid {
                    a: params[0],
                    c: params[1],
                }
            }
            other => return Err(MembershipError::UnknownType(other.to_string())),
        };
        Ok(membership)
    }

    /// MATLAB's type name.
    pub fn matlab_name(&self) -> &'static str {
        match self {
            Membership::Triangle { .. } => "trimf",
            Membership::Trapezoid { .. } => "trapmf",
            Membership::Gaussian { .. } => "gaussmf",
            Membership::Bell { .. } => "gbellmf",
            Membership::Sigmoid { .. } => "sigmf",
        }
    }

    /// The parameters in MATLAB's order.
    pub fn params(&self) -> Vec<f64> {
        match *self {
            Membership::Triangle { a, b, c } => vec![a, b, c],
            Membership::Trapezoid { a, b, c, d } => vec![a, b, c, d],
            Membership::Gaussian { sigma, c } => vec![sigma, c],
            Membership::Bell { a, b, c } => vec![a, b, c],
            Membership::Sigmoid { a, c } => vec![a, c],
        }
    }

    /// The degree of membership of `x`, in [0, 1].
    pub fn degree(&self, x: f64) -> f64 {
        match *self {
            Membership::Triangle { a, b, c } => {
                // MATLAB's order of cases: outside [a, c] is 0, then the peak is 1.
                if x == b {
                    1.0
                } else if x <= a || x >= c {
                    0.0
                } else if x < b {
                    (x - a) / (b - a)
                } else {
                    (c - x) / (c - b)
                }
            }
            Membership::Trapezoid { a, b, c, d } => {
                let rising = if x >= b {
                    1.0
                } else if x < a {
                    0.0
                } else {
                    (x - a) / (b - a)
                };
                let falling = if x <= c {
                    1.0
                } else if x > d {
                    0.0
                } else {
                    (d - x) / (d - c)
                };
                rising.min(falling)
            }
            Membership::Gaussian { sigma, c } => (-(x - c).powi(2) / (2.0 * sigma * sigma)).exp(),
            Membership::Bell { a, b, c } => 1.0 / (1.0 + ((x - c) / a).abs().powf(2.0 * b)),
            Membership::Sigmoid { a, c } => 1.0 / (1.0 + (-a * (x - c)).exp()),
        }
    }

    /// Whether it is a triangle or a trapezoid, linear between its corners.
    pub fn is_piecewise_linear(&self) -> bool {
        matches!(self, Membership::Triangle { .. } | Membership::Trapezoid { .. })
    }

    /// The corners of a piecewise-linear function (`None` for the curved ones): between two
    /// consecutive corners the function is linear.
    pub fn corners(&self) -> Option<Vec<f64>> {
        match *self {
            Membership::Triangle { a, b, c } => Some(vec![a, b, c]),
            Membership::Trapezoid { a, b, c, d } => Some(vec![a, b, c, d]),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn triangle_by_hand() {
        let t = Membership::Triangle {
            a: 0.0,
            b: 50.0,
            c: 100.0,
        };
        assert_eq!(t.degree(25.0), 0.5);
        assert_eq!(t.degree(50.0), 1.0);
        assert_eq!(t.degree(80.0), 0.4);
        assert_eq!(t.degree(-1.0), 0.0);
        assert_eq!(t.degree(100.0), 0.0);
    }

    #[test]
    fn degenerate_triangle_has_no_shoulder() {
        // The paper's "very far" [66 100 100]: full at 100, nothing just above.
        let t = Membership::Triangle {
            a: 66.0,
            b: 100.0,
            c: 100.0,
        };
        assert_eq!(t.degree(100.0), 1.0);
        assert_eq!(t.degree(100.0 + 1e-9), 0.0);
        assert_eq!(t.degree(83.0), 0.5);
        let left = Membership::Triangle {
            a: 0.0,
            b: 0.0,
            c: 33.0,
        };
        assert_eq!(left.degree(0.0), 1.0);
        assert_eq!(left.degree(-1e-9), 0.0);
    }

    #[test]
    fn trapezoid_by_hand() {
        let t = Membership::Trapezoid {
            a: 0.0,
            b: 10.0,
            c: 20.0,
            d: 40.0,
        };
        assert_eq!(t.degree(5.0), 0.5);
        assert_eq!(t.degree(15.0), 1.0);
        assert_eq!(t.degree(30.0), 0.5);
        assert_eq!(t.degree(41.0), 0.0);
    }

    #[test]
    fn curved_functions_by_hand() {
        let g = Membership::Gaussian { sigma: 2.0, c: 1.0 };
        assert!((g.degree(3.0) - (-0.5f64).exp()).abs() < 1e-15);
        let bell = Membership::Bell { a: 2.0, b: 1.0, c: 0.0 };
        assert!((bell.degree(2.0) - 0.5).abs() < 1e-15);
        let s = Membership::Sigmoid { a: 2.0, c: 1.0 };
        assert!((s.degree(1.0) - 0.5).abs() < 1e-15);
    }

    #[test]
    fn bad_parameters_are_errors() {
        assert!(matches!(
            Membership::from_matlab("trimf", &[3.0, 2.0, 1.0]),
            Err(MembershipError::Shape(_))
        ));
        assert!(matches!(
            Membership::from_matlab("trimf", &[1.0, 2.0]),
            Err(MembershipError::ParameterCount { .. })
        ));
        assert!(matches!(
            Membership::from_matlab("zmf", &[1.0, 2.0]),
            Err(MembershipError::UnknownType(_))
        ));
        assert!(matches!(
            Membership::from_matlab("gaussmf", &[f64::NAN, 2.0]),
            Err(MembershipError::NotFinite)
        ));
    }
}
