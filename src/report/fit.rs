//! Growth exponents: least-squares fits of t = c·n^e in log–log space, so a user can predict
//! the cost of their own volume from a few measured sizes.

/// A fitted power law `y = coefficient · x^exponent`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct PowerLaw {
    /// The growth exponent e.
    pub exponent: f64,
    /// The coefficient c.
    pub coefficient: f64,
    /// Coefficient of determination of the log–log fit (1 = exact).
    pub r_squared: f64,
}

impl PowerLaw {
    /// The fitted value at `x`.
    pub fn at(&self, x: f64) -> f64 {
        self.coefficient * x.powf(self.exponent)
    }
}

/// Fits a power law through the points with positive, finite x and y; `None` with fewer than
/// two such points or when all x are equal.
pub fn power_law(points: &[(f64, f64)]) -> Option<PowerLaw> {
    let logs: Vec<(f64, f64)> = points
        .iter()
        .filter(|(x, y)| *x > 0.0 && *y > 0.0 && x.is_finite() && y.is_finite())
        .map(|(x, y)| (x.ln(), y.ln()))
        .collect();
    if logs.len() < 2 {
        return None;
    }
    let n = logs.len() as f64;
    let mx = logs.iter().map(|p| p.0).sum::<f64>() / n;
    let my = logs.iter().map(|p| p.1).sum::<f64>() / n;
    let sxx: f64 = logs.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let sxy: f64 = logs.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let syy: f64 = logs.iter().map(|p| (p.1 - my).powi(2)).sum();
    if sxx <= f64::EPSILON * n {
        return None;
    }
    let exponent = sxy / sxx;
    let intercept = my - exponent * mx;
    let residual: f64 = logs
        .iter()
        .map(|p| (p.1 - intercept - exponent * p.0).powi(2))
        .sum();
    let r_squared = if syy > 0.0 { 1.0 - residual / syy } else { 1.0 };
    Some(PowerLaw {
        exponent,
        coefficient: intercept.exp(),
        r_squared,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recovers_an_exact_power_law() {
        let pts: Vec<(f64, f64)> = [1e3f64, 1e4, 1e5, 1e6]
            .iter()
            .map(|&x| (x, 3e-6 * x.powf(1.2)))
            .collect();
        let f = power_law(&pts).unwrap();
        assert!((f.exponent - 1.2).abs() < 1e-9, "{f:?}");
        assert!((f.coefficient - 3e-6).abs() < 1e-12);
        assert!((f.r_squared - 1.0).abs() < 1e-9);
        assert!((f.at(1e7) - 3e-6 * 1e7f64.powf(1.2)).abs() / f.at(1e7) < 1e-9);
    }

    #[test]
    fn degenerate_inputs_give_none() {
        assert!(power_law(&[]).is_none());
        assert!(power_law(&[(10.0, 1.0)]).is_none());
        assert!(power_law(&[(10.0, 1.0), (10.0, 2.0)]).is_none());
        // Zero or negative values cannot be on a log scale and are left out.
        assert!(power_law(&[(10.0, 0.0), (100.0, 1.0)]).is_none());
    }
}
