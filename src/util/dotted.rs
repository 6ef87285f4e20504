//! Setting one value of a TOML document by its dotted key (`flow.speed`,
//! `env.field.sources.1.strength`, `scenario.env.reward.turn`): what sweeps and resumed runs
//! change.

/// Where `key` leads in `doc` (tables by name, arrays by index); with `create`, a missing
/// last part of a table is made (the key of an optional setting left out of a frozen file).
/// The error says which part is wrong.
pub fn slot<'a>(doc: &'a mut toml::Value, key: &str, create: bool) -> Result<&'a mut toml::Value, String> {
    let parts: Vec<&str> = key.split('.').collect();
    let mut slot = doc;
    for (i, part) in parts.iter().enumerate() {
        let last = i + 1 == parts.len();
        slot = match slot {
            toml::Value::Table(t) => {
                if create && last {
                    // (The placeholder is overwritten by the caller.)
                    t.entry(part.to_string()).or_insert(toml::Value::Boolean(false))
                } else {
                    t.get_mut(*part).ok_or_else(|| format!("there is no `{part}`"))?
                }
            }
            toml::Value::Array(a) => {
                let k: usize = part.parse().map_err(|_| format!("`{part}` must be an index into an array"))?;
                let n = a.len();
                a.get_mut(k).ok_or_else(|| format!("index {k} is past the array's {n} entries"))?
            }
            _ => return Err(format!("`{part}` is below a value, not a table")),
        };
    }
    Ok(slot)
}

/// `text` as one TOML value (`20`, `0.5`, `true`, `"refuse"`, `[1, 2]`); a bare word is taken
/// as a string.
pub fn parse_value(text: &str) -> toml::Value {
    match toml::from_str::<toml::Table>(&format!("v = {text}")) {
        Ok(mut t) => t.remove("v").unwrap_or(toml::Value::String(text.into())),
        Err(_) => toml::Value::String(text.into()),
    }
}
