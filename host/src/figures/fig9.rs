//! Paper Fig. 9.

use std::path::Path;

/// Write Fig. 9 as SVG to `out`.
pub fn write(_out: &Path) -> Result<(), String> {
    Err("figure 9 is not implemented yet".into())
}
