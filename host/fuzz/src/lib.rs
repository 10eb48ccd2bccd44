//! The check every fuzzed file parser of the host gets: no panic (the
//! fuzzer sees those), and an error that names a field.
//!
//! A parser error for a document that is valid TOML must start with the
//! field's path and `": "` (as `glance_planner::toml_de` writes them, and
//! the validation errors do): `.` (the document itself) or a path whose
//! first key is one of the document's own keys (a bad or unknown field)
//! or of the schema's top-level fields (a missing one; a semantic check).
//! A document that is not TOML gets the TOML parser's line and column.
//!
//! A new parser (say, of suite files) is one more target of a few lines:
//!
//! ```ignore
//! fuzz_target!(|data: &[u8]| {
//!     glance_host_fuzz::check_parser(data, SUITE_FIELDS, |t| Suite::parse(t).map(|_| ()));
//! });
//! ```

/// Check `parse` on `data` (as UTF-8; other bytes are not a file this
/// parser is given): never a panic, and every error names a field, see
/// the crate docs. `schema` lists the top-level fields of the format.
pub fn check_parser(data: &[u8], schema: &[&str], parse: impl Fn(&str) -> Result<(), String>) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Err(e) = parse(text) else {
        return;
    };
    let Ok(doc) = text.parse::<toml::Table>() else {
        assert!(e.contains("line "), "a syntax error without its line: {e}");
        return;
    };
    let named = e.split_once(": ").is_some_and(|(path, _)| {
        let root = path.split(['.', '[']).next().unwrap_or("");
        path == "." || doc.contains_key(root) || schema.contains(&root)
    });
    assert!(
        named,
        "the error does not name a field: {e:?}\n--- input ---\n{text}"
    );
}
