//! `glance figure N --out FILE`: the paper's figures as SVG.

use std::path::PathBuf;

use clap::Args;

/// Arguments of `glance figure`.
#[derive(Debug, Args)]
pub struct FigureArgs {
    /// Which figure of the paper: 3, 5, 9 or 11 (its part (a): the search
    /// area of each ambiguous feature).
    pub number: u32,
    /// Where to write the SVG.
    #[arg(long)]
    pub out: PathBuf,
}

/// Write the requested figure.
pub fn run(args: FigureArgs) -> Result<(), String> {
    match args.number {
        3 => glance_eval::figures::fig3::write(&args.out),
        5 => glance_eval::figures::fig5::write(&args.out),
        9 => glance_eval::figures::fig9::write(&args.out),
        11 => glance_eval::figures::fig11::write(&args.out),
        n => Err(format!(
            "no figure {n}: glance draws figures 3, 5, 9 and 11 (and plans with `glance plan --svg`)"
        )),
    }
}
