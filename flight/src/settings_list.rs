//! The settings as `flyloop settings` lists them (text, Markdown for the guide's settings page,
//! JSON for tools): every row of [`SETTINGS`] with its default, the embedded default scenario's
//! value, unit, allowed range and meaning.

use crate::scenario::{Scenario, DEFAULT_SCENARIO};
use crate::settings::{shown, Ty, SETTINGS};
use serde::Serialize;

/// One row of `flyloop settings --json`.
#[derive(Debug, Clone, Serialize)]
pub struct SettingRow {
    pub path: String,
    #[serde(rename = "type")]
    pub ty: String,
    /// The value when the field is left out of a scenario file ("none": no value).
    pub default: String,
    /// The value in the embedded default scenario (what `flyloop run` with no file flies).
    pub default_scenario: String,
    pub unit: String,
    pub allowed: String,
    /// The allowed range as numbers, for tools: `{"min", "max", "min_excluded", "zero_allowed"}`
    /// (numbers and integers), or `null`.
    pub range: Option<serde_json::Value>,
    /// The allowed words or whole numbers, for tools, or `null`.
    pub choices: Option<serde_json::Value>,
    pub meaning: String,
    /// Whether `--set` can set it (the `[[swap]]` entries are written in a file, or given with
    /// `flyloop run --swap-*`).
    pub settable: bool,
    pub optional: bool,
    pub required_in_table: bool,
}

fn lookup<'a>(t: &'a toml::Table, path: &str) -> Option<&'a toml::Value> {
    let mut parts = path.split('.');
    let mut v = t.get(parts.next()?)?;
    for p in parts {
        v = v.as_table()?.get(p)?;
    }
    Some(v)
}

/// Every setting with its default, as `flyloop settings` prints it.
pub fn rows() -> Vec<SettingRow> {
    let defaults = toml::Table::try_from(Scenario::default()).unwrap_or_default();
    let embedded: toml::Table = toml::from_str(DEFAULT_SCENARIO).unwrap_or_default();
    SETTINGS
        .iter()
        .map(|s| {
            let default = if s.path.starts_with("swap[]") || s.path.contains(".pulse.") {
                if s.required {
                    "none (required in its table)".to_string()
                } else {
                    match s.path.rsplit('.').next() {
                        Some("inherit_state") => "false".into(),
                        _ => "none".into(),
                    }
                }
            } else if s.ty == Ty::Params {
                "{} (the file's values)".into()
            } else {
                lookup(&defaults, s.path)
                    .map(shown)
                    .unwrap_or_else(|| "none".into())
            };
            let default_scenario = lookup(&embedded, s.path)
                .map(shown)
                .unwrap_or_else(|| default.clone());
            SettingRow {
                path: if s.ty == Ty::Params {
                    format!("{}.NAME", s.path)
                } else {
                    s.path.to_string()
                },
                ty: s.ty.name().to_string(),
                default,
                default_scenario,
                unit: s.unit.to_string(),
                allowed: s.ty.allowed(),
                range: match s.ty {
                    Ty::Int { min, max, zero } => Some(serde_json::json!({
                        "min": min, "max": max, "min_excluded": false, "zero_allowed": zero
                    })),
                    Ty::Float {
                        min,
                        max,
                        open,
                        zero,
                    } => Some(serde_json::json!({
                        "min": min, "max": max, "min_excluded": open, "zero_allowed": zero
                    })),
                    Ty::Vec3 { min, max } => Some(serde_json::json!({
                        "min": min, "max": max, "min_excluded": false, "zero_allowed": min <= 0.0
                    })),
                    _ => None,
                },
                choices: match s.ty {
                    Ty::IntSet(v) => Some(serde_json::json!(v)),
                    Ty::Enum(w) | Ty::EnumList(w) => Some(serde_json::json!(w)),
                    _ => None,
                },
                meaning: s.meaning.to_string(),
                settable: !s.path.starts_with("swap[]"),
                optional: s.optional,
                required_in_table: s.required,
            }
        })
        .collect()
}

/// The settings as a Markdown table (the one in docs/guide/settings.md).
pub fn markdown() -> String {
    let esc = |t: &str| t.replace('|', "\\|");
    let mut out = String::from(
        "| path | type | default | unit | allowed | meaning |\n|---|---|---|---|---|---|\n",
    );
    for r in rows() {
        let default = if r.default_scenario != r.default {
            format!(
                "`{}` (default scenario: `{}`)",
                r.default, r.default_scenario
            )
        } else {
            format!("`{}`", r.default)
        };
        out.push_str(&format!(
            "| `{}` | {} | {} | {} | {} | {} |\n",
            r.path,
            esc(&r.ty),
            esc(&default),
            esc(&r.unit),
            esc(&r.allowed),
            esc(&r.meaning)
        ));
    }
    out
}

/// The settings as aligned text.
pub fn text() -> String {
    let mut out = String::new();
    for r in rows() {
        out.push_str(&format!("{}  ({}", r.path, r.ty));
        if !r.unit.is_empty() {
            out.push_str(&format!(", {}", r.unit));
        }
        out.push_str(&format!(")\n    default {}", r.default));
        if r.default_scenario != r.default {
            out.push_str(&format!(" (default scenario: {})", r.default_scenario));
        }
        out.push_str(&format!("; allowed: {}\n    {}\n", r.allowed, r.meaning));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `circuit.file`'s meaning lists the shipped circuits by name: every one of them (it used
    /// to leave out `pd-time-delayed-3axis`, so `flyloop settings` did not tell a user the
    /// three-axis PD could be named).
    #[test]
    fn circuit_file_names_every_shipped_circuit() {
        let f = SETTINGS.iter().find(|s| s.path == "circuit.file").unwrap();
        let listed: Vec<&str> = f.meaning.split(['(', ')', ',']).map(str::trim).collect();
        for name in circuit::shipped::shipped_names() {
            assert!(
                listed.contains(&name),
                "circuit.file's meaning does not name the shipped circuit {name}: {}",
                f.meaning
            );
        }
    }

    #[test]
    fn every_setting_is_listed_once_with_its_defaults() {
        let rows = rows();
        assert_eq!(rows.len(), SETTINGS.len());
        let wb = rows.iter().find(|r| r.path == "run.wingbeats").unwrap();
        assert_eq!(wb.ty, "integer");
        assert_eq!(wb.default, "200");
        assert!(wb.settable && !wb.optional);
        let md = markdown();
        assert!(md.starts_with("| path | type | default | unit | allowed | meaning |\n"));
        assert_eq!(md.lines().count(), SETTINGS.len() + 2);
        assert!(md.contains("| `run.wingbeats` | integer | `200` | wingbeats | 1 to 100000 |"));
        let text = text();
        assert!(
            text.starts_with("run.wingbeats  (integer, wingbeats)\n    default 200"),
            "{}",
            &text[..80]
        );
    }
}
