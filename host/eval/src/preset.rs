//! The firmware's named threshold presets, as the command line names them
//! (`glance daemon --preset`, `glance eval stereo --preset`).

use glance_firmware::Config;

/// A named firmware configuration (thresholds with the default rig).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
#[non_exhaustive]
pub enum Preset {
    /// `Config::DEFAULT`: model.md §2–§3 as written (synthetic cameras, the
    /// board's boot configuration).
    Spec,
    /// `Config::REAL_CAMERA`: real, textured, slightly blurred edges, with
    /// large segment tables (what `glance eval stereo` measures at full
    /// size; the default of [`Preset::default`]).
    #[default]
    RealCamera,
    /// `Config::REAL_CAMERA_BOARD`: the real-camera matcher with a right
    /// acceptance, `corr_var` and "none of these" chosen at board scale and
    /// without the neighbourhood support (what `glance daemon` sends by
    /// default).
    RealCameraBoard,
}

impl Preset {
    /// The firmware configuration of the preset (default rig).
    pub fn config(self) -> Config {
        match self {
            Preset::Spec => Config::DEFAULT,
            Preset::RealCamera => Config::REAL_CAMERA,
            Preset::RealCameraBoard => Config::REAL_CAMERA_BOARD,
        }
    }

    /// The name on the command line and in the JSON.
    pub fn name(self) -> &'static str {
        match self {
            Preset::Spec => "spec",
            Preset::RealCamera => "real-camera",
            Preset::RealCameraBoard => "real-camera-board",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::ValueEnum;

    /// The names are clap's, so `--preset NAME` and the JSON agree.
    #[test]
    fn names_are_the_command_line_values() {
        for p in Preset::value_variants() {
            let v = p.to_possible_value().expect("no variant is skipped");
            assert_eq!(v.get_name(), p.name());
        }
    }
}
