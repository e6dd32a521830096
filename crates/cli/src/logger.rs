//! The smallest logger that does the job: records to stderr, with the time since start.

use std::sync::OnceLock;
use std::time::Instant;

struct Stderr {
    start: Instant,
}

impl log::Log for Stderr {
    fn enabled(&self, m: &log::Metadata<'_>) -> bool {
        m.level() <= log::max_level()
    }
    fn log(&self, r: &log::Record<'_>) {
        if self.enabled(r.metadata()) {
            eprintln!(
                "[{:>9.3} {:<5}] {}",
                self.start.elapsed().as_secs_f64(),
                r.level(),
                r.args()
            );
        }
    }
    fn flush(&self) {}
}

static LOGGER: OnceLock<Stderr> = OnceLock::new();

/// Logs warnings, then info (`-v`), then debug (`-vv`: every line on the wire).
pub fn init(verbose: u8) {
    let l = LOGGER.get_or_init(|| Stderr {
        start: Instant::now(),
    });
    if log::set_logger(l).is_ok() {
        log::set_max_level(match verbose {
            0 => log::LevelFilter::Warn,
            1 => log::LevelFilter::Info,
            _ => log::LevelFilter::Debug,
        });
    }
}
