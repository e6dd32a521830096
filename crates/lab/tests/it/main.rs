//! Integration tests of the laboratory drivers against the emulator.

mod facility;
mod fuzz;
mod gcs;
mod mercury;
mod replay;

use std::cell::RefCell;
use std::rc::Rc;
use std::time::Duration;

use sunline_lab::emulator::{Emulator, EmulatorConfig, MemoryPort, Shared};
use sunline_lab::link::Link;

/// An emulator whose time runs `speedup` times faster, with Table 1's stages.
pub fn emulator(mut cfg: EmulatorConfig, speedup: f64) -> Shared {
    cfg.speedup = speedup;
    std::sync::Arc::new(std::sync::Mutex::new(Emulator::new(cfg)))
}

/// A link into `e`, in memory.
pub fn memory_link(e: &Shared, timeout_ms: u64) -> Rc<RefCell<Link>> {
    Rc::new(RefCell::new(Link::new(
        Box::new(MemoryPort::new(std::sync::Arc::clone(e))),
        Duration::from_millis(timeout_ms),
    )))
}
