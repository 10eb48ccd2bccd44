//! TOML text into a schema type, with errors that name the field: every
//! error of a file that is valid TOML says where in the schema it is, as
//! a path (`obstacles[0].polygon[1][1]: invalid type: string "b",
//! expected f64 (line 27, column 5)`), not only the line it is on (a
//! value that spans lines would otherwise be reported without its key).
//! Syntax errors (not TOML at all) give the line and column. The scene
//! files of the planner and of the demo are read through it.

use serde::de::DeserializeOwned;

/// Line and column (1-based) of byte `at` of `text`.
fn line_column(text: &str, at: usize) -> (usize, usize) {
    let before = text.get(..at.min(text.len())).unwrap_or(text);
    let line = before.matches('\n').count() + 1;
    let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, column)
}

/// Deserialize `text` (a whole TOML document) into `T`. The error of a
/// document that does not fit the schema starts with the field's path
/// (`.` is the document itself, e.g. for a missing top-level field, which
/// the message names) and ends with the line and column.
pub fn from_str<T: DeserializeOwned>(text: &str) -> Result<T, String> {
    let de = toml::Deserializer::parse(text).map_err(|e| e.to_string().trim_end().to_string())?;
    serde_path_to_error::deserialize(de).map_err(|e| {
        let path = e.path().to_string();
        let inner = e.inner();
        let at = inner
            .span()
            .map(|s| {
                let (l, c) = line_column(text, s.start);
                format!(" (line {l}, column {c})")
            })
            .unwrap_or_default();
        format!("{path}: {}{at}", inner.message().trim_end())
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Deserialize;

    #[derive(Debug, Deserialize)]
    #[serde(deny_unknown_fields)]
    struct Doc {
        #[allow(dead_code)]
        name: String,
        #[allow(dead_code)]
        shapes: Vec<Shape>,
    }

    #[derive(Debug, Deserialize)]
    #[serde(deny_unknown_fields)]
    struct Shape {
        #[allow(dead_code)]
        polygon: Vec<[f64; 2]>,
    }

    /// A bad value on a line of its own is reported with its full path,
    /// though its key is lines above it.
    #[test]
    fn errors_name_the_field_path() {
        let text = "name = \"a\"\n[[shapes]]\npolygon = [\n  [0.0, 0.0],\n  [1.0, \"b\"],\n]\n";
        let e = from_str::<Doc>(text).unwrap_err();
        assert!(e.starts_with("shapes[0].polygon[1][1]: "), "{e}");
        assert!(
            e.contains("invalid type: string \"b\", expected f64"),
            "{e}"
        );
        assert!(e.ends_with("(line 5, column 9)"), "{e}");
        let e = from_str::<Doc>("name = \"a\"\nshapes = []\ncolour = 1\n").unwrap_err();
        assert!(e.starts_with("colour: unknown field `colour`"), "{e}");
        let e = from_str::<Doc>("shapes = []\n").unwrap_err();
        assert!(e.contains("missing field `name`"), "{e}");
        // Not TOML: the line and column.
        let e = from_str::<Doc>("name = \n").unwrap_err();
        assert!(e.contains("line 1"), "{e}");
    }
}
