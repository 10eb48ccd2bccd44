//! Paper Fig. 5.

use std::path::Path;

/// Write Fig. 5 as SVG to `out`.
pub fn write(_out: &Path) -> Result<(), String> {
    Err("figure 5 is not implemented yet".into())
}
