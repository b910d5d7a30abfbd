//! The scene-key reference (`docs/scene-keys.md`, `piezostep keys`),
//! generated from the schema: schemars derives a JSON Schema from the
//! types in `schema.rs` (their doc comments become descriptions, serde's
//! defaults become defaults), and this module walks it into one Markdown
//! table per top-level section. Nothing here is written by hand except the
//! loader's own key, `extends`, so the reference cannot drift from what
//! the loader accepts (a test regenerates it and compares).

use super::Scene;
use serde_json::{Map, Value};

/// One row of the reference: a dotted key and what it takes.
#[derive(Clone, Debug, PartialEq)]
pub struct KeyRow {
    /// Dotted key as `--set` and `--vary` take it (`[]` marks a list of
    /// tables, `instrument.filters[].order`).
    pub key: String,
    /// The value's type (`number`, `integer ≥ 0`, `"a" | "b"`, `[number; 2]`, …).
    pub kind: String,
    /// Default value as TOML would write it, "required", or "—" (omitted
    /// means absent).
    pub default: String,
    /// The field's doc comment (units included).
    pub meaning: String,
}

/// The loader's own keys, which are not fields of the schema.
const LOADER_KEYS: [(&str, &str, &str); 1] = [(
    "extends",
    "string",
    "A base scene (path relative to this file) that this one overrides, table by table; \
     the base's file names (`engine.model`, `voltage.file`, `voltage.frf`) are re-anchored.",
)];

/// The scene's JSON Schema, as schemars derives it.
pub fn scene_schema() -> Value {
    schemars::schema_for!(Scene).as_value().clone()
}

/// Every key of a scene, grouped by top-level section (`""` for the
/// top-level scalars), sections and keys in alphabetical order (the
/// schema's properties are a sorted map).
pub fn key_rows() -> Vec<(String, Vec<KeyRow>)> {
    rows_of(&scene_schema())
}

fn rows_of(root: &Value) -> Vec<(String, Vec<KeyRow>)> {
    let walker = Walker { root };
    let mut sections: Vec<(String, Vec<KeyRow>)> = vec![(String::new(), Vec::new())];
    let props = root["properties"]
        .as_object()
        .expect("scene schema has properties");
    let required = required_of(root);
    for (name, field) in props {
        let mut rows = Vec::new();
        walker.field(name, field, required.contains(name), None, &mut rows);
        if walker.is_table(field) {
            sections.push((name.clone(), rows));
        } else {
            sections[0].1.extend(rows);
        }
    }
    for (key, kind, meaning) in LOADER_KEYS {
        sections[0].1.push(KeyRow {
            key: key.into(),
            kind: kind.into(),
            default: "—".into(),
            meaning: meaning.into(),
        });
    }
    sections
}

/// The reference as Markdown.
pub fn key_reference() -> String {
    let root = scene_schema();
    let mut md = String::from(
        "# Scene keys\n\n\
         Generated from the scene schema (`src/scene/schema.rs` and the instrument \
         types) by `piezostep keys`; do not edit by hand — `tests/scene_keys.rs` \
         fails when this file is stale. Regenerate with\n\n\
         ```sh\ncargo run --release -- keys > docs/scene-keys.md\n```\n\n\
         Every key can be set in the scene file, with `--set key=value` and \
         varied with `sweep --vary`. Units are SI. \"required\": the section \
         needs it; \"—\": omitted means not used. How scenes are written and \
         checked: [scenes.md](scenes.md).\n",
    );
    for (section, rows) in rows_of(&root) {
        let title = if section.is_empty() {
            "Top level".to_string()
        } else {
            format!("`[{section}]`")
        };
        md += &format!("\n## {title}\n\n");
        if let Some(d) = root["properties"]
            .get(&section)
            .and_then(|f| describe(&root, f))
        {
            md += &format!("{}\n\n", one_line(&d));
        }
        md += "| key | type | default | meaning |\n|---|---|---|---|\n";
        for r in rows {
            md += &format!(
                "| `{}` | {} | {} | {} |\n",
                r.key,
                cell(&r.kind),
                cell(&r.default),
                cell(&r.meaning)
            );
        }
    }
    md
}

struct Walker<'a> {
    root: &'a Value,
}

impl Walker<'_> {
    /// Follow `$ref`s to the definition.
    fn resolve<'b>(&'b self, node: &'b Value) -> &'b Value {
        match node.get("$ref").and_then(Value::as_str) {
            Some(r) => {
                let name = r.rsplit('/').next().unwrap_or(r);
                self.resolve(&self.root["$defs"][name])
            }
            None => node,
        }
    }

    /// The non-null alternative of an `Option` (`anyOf [T, null]`), or the
    /// node itself.
    fn unwrap_option<'b>(&'b self, node: &'b Value) -> (&'b Value, bool) {
        if let Some(alts) = node.get("anyOf").and_then(Value::as_array) {
            let some: Vec<&Value> = alts.iter().filter(|a| a["type"] != "null").collect();
            if some.len() == 1 && alts.len() == 2 {
                return (self.resolve(some[0]), true);
            }
        }
        (self.resolve(node), false)
    }

    /// Whether a field is a table of its own (a struct or a tagged enum).
    fn is_table(&self, node: &Value) -> bool {
        let (t, _) = self.unwrap_option(node);
        t.get("properties").is_some() || tagged_variants(t).is_some()
    }

    /// Rows for the field `key` (and its sub-keys, for a table).
    fn field(
        &self,
        key: &str,
        node: &Value,
        required: bool,
        parent_default: Option<&Value>,
        rows: &mut Vec<KeyRow>,
    ) {
        let description = describe(self.root, node);
        let default = node.get("default").or(parent_default);
        let (t, optional) = self.unwrap_option(node);
        if let Some(props) = t.get("properties").and_then(Value::as_object) {
            let req = required_of(t);
            for (name, sub) in props {
                let sub_default = default.and_then(|d| d.get(name));
                self.field(
                    &format!("{key}.{name}"),
                    sub,
                    req.contains(name),
                    sub_default,
                    rows,
                );
            }
            return;
        }
        if let Some(variants) = tagged_variants(t) {
            self.tagged(key, &variants, description.unwrap_or_default(), rows);
            return;
        }
        if let Some(item) = t.get("items").map(|i| self.resolve(i)) {
            if item.get("properties").is_some() {
                let req = required_of(item);
                for (name, sub) in item["properties"].as_object().unwrap() {
                    self.field(
                        &format!("{key}[].{name}"),
                        sub,
                        req.contains(name),
                        None,
                        rows,
                    );
                }
                return;
            }
        }
        let notes = choices(t).unwrap_or_default();
        let meaning = with_notes(&description.unwrap_or_default(), &notes);
        rows.push(KeyRow {
            key: key.to_string(),
            kind: self.kind(t),
            default: default_text(default, required, optional),
            meaning,
        });
    }

    /// An internally tagged enum (`method = "lowpass"` with its fields).
    fn tagged(
        &self,
        key: &str,
        variants: &[(String, &Value)],
        description: String,
        rows: &mut Vec<KeyRow>,
    ) {
        let tag = variants_tag(variants);
        let notes: Vec<(String, Option<String>)> = variants
            .iter()
            .map(|(n, v)| {
                (
                    n.clone(),
                    v.get("description")
                        .and_then(Value::as_str)
                        .map(String::from),
                )
            })
            .collect();
        rows.push(KeyRow {
            key: format!("{key}.{tag}"),
            kind: choice_kind(&notes),
            default: "required".into(),
            meaning: with_notes(&description, &notes),
        });
        for (name, v) in variants {
            let req = required_of(v);
            for (field, sub) in v["properties"].as_object().into_iter().flatten() {
                if field == &tag {
                    continue;
                }
                let before = rows.len();
                self.field(
                    &format!("{key}.{field}"),
                    sub,
                    req.contains(field),
                    None,
                    rows,
                );
                for r in &mut rows[before..] {
                    r.meaning = format!("({tag} = \"{name}\") {}", r.meaning);
                }
            }
        }
    }

    /// A value's type in words.
    fn kind(&self, t: &Value) -> String {
        if let Some(values) = choices(t) {
            return choice_kind(&values);
        }
        let ty = match &t["type"] {
            Value::String(s) => s.clone(),
            Value::Array(a) => a
                .iter()
                .filter_map(Value::as_str)
                .filter(|s| *s != "null")
                .collect::<Vec<_>>()
                .join(" or "),
            _ => "value".into(),
        };
        match ty.as_str() {
            "array" => {
                let item = t
                    .get("items")
                    .map(|i| self.kind(self.resolve(i)))
                    .unwrap_or_else(|| "value".into());
                match (t.get("minItems"), t.get("maxItems")) {
                    (Some(a), Some(b)) if a == b => format!("[{item}; {a}]"),
                    _ => format!("[{item}]"),
                }
            }
            "integer" if t.get("minimum").and_then(Value::as_f64) == Some(0.0) => {
                "integer ≥ 0".into()
            }
            other => other.to_string(),
        }
    }
}

/// The choices of a unit-variant enum (`enum`, or `oneOf` of `const`s with
/// their doc comments): (value, description).
fn choices(t: &Value) -> Option<Vec<(String, Option<String>)>> {
    if let Some(e) = t.get("enum").and_then(Value::as_array) {
        return Some(
            e.iter()
                .filter_map(Value::as_str)
                .map(|v| (v.to_string(), None))
                .collect(),
        );
    }
    let alts = t.get("oneOf")?.as_array()?;
    alts.iter()
        .map(|a| {
            let value = a.get("const").and_then(Value::as_str)?;
            let d = a
                .get("description")
                .and_then(Value::as_str)
                .map(String::from);
            Some((value.to_string(), d))
        })
        .collect()
}

/// `"a" | "b"`.
fn choice_kind(choices: &[(String, Option<String>)]) -> String {
    choices
        .iter()
        .map(|(v, _)| format!("\"{v}\""))
        .collect::<Vec<_>>()
        .join(" | ")
}

/// A description followed by each documented choice's own.
fn with_notes(description: &str, choices: &[(String, Option<String>)]) -> String {
    let mut text = one_line(description);
    for (value, d) in choices {
        if let Some(d) = d {
            text += &format!(" `\"{value}\"`: {}", one_line(d));
        }
    }
    text
}

/// The variants of an internally tagged enum: (tag value, variant schema).
fn tagged_variants(t: &Value) -> Option<Vec<(String, &Value)>> {
    let alts = t.get("oneOf")?.as_array()?;
    alts.iter()
        .map(|a| {
            let props = a.get("properties")?.as_object()?;
            props.values().find_map(|p| {
                p.get("const")
                    .and_then(Value::as_str)
                    .map(|c| (c.to_string(), a))
            })
        })
        .collect()
}

/// The tag field's name (the property every variant gives a `const`).
fn variants_tag(variants: &[(String, &Value)]) -> String {
    let props: &Map<String, Value> = variants[0].1["properties"].as_object().unwrap();
    props
        .iter()
        .find(|(_, p)| p.get("const").is_some())
        .map(|(k, _)| k.clone())
        .unwrap_or_default()
}

fn required_of(t: &Value) -> Vec<String> {
    t.get("required")
        .and_then(Value::as_array)
        .map(|a| {
            a.iter()
                .filter_map(Value::as_str)
                .map(String::from)
                .collect()
        })
        .unwrap_or_default()
}

/// A field's description, else its type's.
fn describe(root: &Value, node: &Value) -> Option<String> {
    if let Some(d) = node.get("description").and_then(Value::as_str) {
        return Some(d.to_string());
    }
    let r = node.get("$ref").and_then(Value::as_str)?;
    let name = r.rsplit('/').next()?;
    root["$defs"][name]
        .get("description")
        .and_then(Value::as_str)
        .map(String::from)
}

fn default_text(default: Option<&Value>, required: bool, optional: bool) -> String {
    match default {
        Some(Value::Null) | None if required && !optional => "required".into(),
        Some(Value::Null) | None => "—".into(),
        Some(v) => toml_text(v),
    }
}

/// A JSON value as TOML writes it (`"a"`, `1e-5`, `[1.0, 1.0]`, `true`).
fn toml_text(v: &Value) -> String {
    match v {
        Value::String(s) => format!("\"{s}\""),
        Value::Number(n) if n.is_f64() => format!("{:?}", n.as_f64().unwrap_or(f64::NAN)),
        Value::Number(n) => n.to_string(),
        Value::Array(a) => format!(
            "[{}]",
            a.iter().map(toml_text).collect::<Vec<_>>().join(", ")
        ),
        Value::Object(_) => "(table)".into(),
        other => other.to_string(),
    }
}

/// Doc-comment paragraphs joined into one line.
fn one_line(text: &str) -> String {
    text.split_whitespace().collect::<Vec<_>>().join(" ")
}

/// Escape a Markdown table cell.
fn cell(text: &str) -> String {
    text.replace('|', "\\|")
}
