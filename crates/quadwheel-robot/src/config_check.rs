//! The check every TOML config of the project gets before it is used: every number finite. A
//! config's own `validate` then checks each value's range; this one catches what those leave out
//! (a NaN passes no comparison, so `x > 0.0` refuses it but `!(x < 0.0)` does not).

/// The first float of `value` (tables searched in key order, arrays in order) that is NaN or infinite: its
/// dotted path (`task.epsilon`, `mppi.weights[2]`) and value.
pub fn first_non_finite(value: &toml::Value) -> Option<(String, f64)> {
    walk(value, String::new())
}

fn walk(value: &toml::Value, path: String) -> Option<(String, f64)> {
    match value {
        toml::Value::Float(x) if !x.is_finite() => Some((path, *x)),
        toml::Value::Table(t) => t.iter().find_map(|(k, v)| {
            let p = if path.is_empty() {
                k.clone()
            } else {
                format!("{path}.{k}")
            };
            walk(v, p)
        }),
        toml::Value::Array(a) => a
            .iter()
            .enumerate()
            .find_map(|(i, v)| walk(v, format!("{path}[{i}]"))),
        _ => None,
    }
}

/// [`first_non_finite`] as the message a loader puts after the file's name: ``Err("`task.epsilon`
/// is NaN: every number of a config must be finite")``.
pub fn check_finite(value: &toml::Value) -> Result<(), String> {
    match first_non_finite(value) {
        Some((path, x)) => Err(format!(
            "`{path}` is {x}: every number of a config must be finite"
        )),
        None => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_first_nan_or_infinity_is_named_by_its_path() {
        let v: toml::Value = toml::from_str("a = 1.0\n[task]\nepsilon = nan\nb = 2\n").unwrap();
        assert_eq!(
            check_finite(&v).unwrap_err(),
            "`task.epsilon` is NaN: every number of a config must be finite"
        );
        let v: toml::Value = toml::from_str("[mppi]\nw = [1.0, -inf]\nn = 3\n").unwrap();
        let (p, x) = first_non_finite(&v).unwrap();
        assert_eq!((p.as_str(), x), ("mppi.w[1]", f64::NEG_INFINITY));
        let v: toml::Value = toml::from_str("a = 1e300\nb = [[0.5]]\nc = \"nan\"\n").unwrap();
        assert!(check_finite(&v).is_ok());
    }
}
