//! Benchmark mode placeholder (filled once the firmware core lands).
use crate::rows::RowSource;
use crate::timer::Ticks;
use crate::WIDTH;

pub fn run(_rows: RowSource<WIDTH>, _ticks: &Ticks) -> bool {
    false
}
