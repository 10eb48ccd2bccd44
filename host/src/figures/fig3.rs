//! Paper Fig. 3.

use std::path::Path;

/// Write Fig. 3 as SVG to `out`.
pub fn write(_out: &Path) -> Result<(), String> {
    Err("figure 3 is not implemented yet".into())
}
