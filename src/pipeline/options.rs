//! Option values written the same way on the command line and in the viewer's scripts.

/// `N` finite comma-separated numbers.
pub fn parse_floats<const N: usize>(s: &str) -> Result<[f32; N], String> {
    let v: Vec<f32> = s
        .split(',')
        .map(|p| {
            p.trim()
                .parse::<f32>()
                .map_err(|_| format!("{p:?} is not a number"))
        })
        .collect::<Result<_, _>>()?;
    v.try_into()
        .ok()
        .filter(|a: &[f32; N]| a.iter().all(|x| x.is_finite()))
        .ok_or_else(|| format!("expected {N} comma-separated numbers, got {s:?}"))
}
