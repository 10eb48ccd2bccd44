//! The paper's figures as SVG (plotters' SVG backend).

pub mod demo;
pub mod fig11;
pub mod fig3;
pub mod fig5;
pub mod fig9;
pub mod plan_svg;
pub mod raster;
pub mod svg;
