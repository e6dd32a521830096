//! `sunline stage-emulator`: PI stage controllers on TCP (loopback) or a pseudo-terminal.

use std::io::Write;
use std::process::ExitCode;
use std::sync::{Arc, Mutex};

use anyhow::{Context, bail};
use sunline_lab::emulator::{self, Dialect, Emulator, EmulatorConfig, FaultConfig};

/// Arguments of `sunline stage-emulator`.
#[derive(clap::Args)]
#[command(group(clap::ArgGroup::new("dialect").args(["gcs", "mercury"])))]
#[command(group(clap::ArgGroup::new("on").required(true).args(["tcp", "pty"])))]
pub struct Args {
    /// Speak GCS 2.0 (the default): one controller with two axes, "1" and "2".
    #[arg(long)]
    gcs: bool,
    /// Speak the Mercury native set: two boards, addresses 0 and 1, one axis each.
    #[arg(long)]
    mercury: bool,
    /// Listen on this loopback address (127.0.0.1:50000 is PI's port).
    #[arg(long, value_name = "ADDR")]
    tcp: Option<String>,
    /// Open a pseudo-terminal and print its path: a serial port for any client.
    #[arg(long)]
    pty: bool,
    /// Controllers on the line (GCS: device numbers 1…, a daisy chain) or boards (Mercury).
    #[arg(long)]
    devices: Option<usize>,
    /// Axes per GCS controller.
    #[arg(long)]
    axes: Option<usize>,
    /// Mercury: encoder counts per degree.
    #[arg(long, default_value_t = 10_000.0)]
    counts_per_deg: f64,
    /// Seed of the stages' arrival errors and of injected faults.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Emulated time runs this many times faster than the clock.
    #[arg(long, default_value_t = 1.0)]
    speedup: f64,
    /// Fault: probability that a reply byte is lost.
    #[arg(long, default_value_t = 0.0)]
    drop_rate: f64,
    /// Fault: every reply this late, ms.
    #[arg(long, default_value_t = 0.0)]
    delay_ms: f64,
    /// Fault: the n-th move ends half way with the servo off and GCS error 1024.
    #[arg(long, value_name = "N")]
    error_1024_on_move: Option<u64>,
    /// Fault: close the connection after this many command lines (once).
    #[arg(long, value_name = "N")]
    disconnect_after_lines: Option<u64>,
    /// Fault (Mercury): characters arriving this soon after a move are lost, ms.
    #[arg(long, default_value_t = 0.0)]
    deaf_after_move_ms: f64,
}

/// Runs `sunline stage-emulator` until it is killed.
pub fn run(args: &Args) -> anyhow::Result<ExitCode> {
    let mut cfg = if args.mercury {
        EmulatorConfig::mercury()
    } else {
        EmulatorConfig::gcs2()
    };
    if let Some(d) = args.devices {
        if d == 0 || d > 16 {
            bail!("--devices {d}: expected 1–16");
        }
        cfg.devices = d;
    }
    if let Some(a) = args.axes {
        if cfg.dialect == Dialect::Mercury && a != 1 {
            bail!("--axes {a}: a Mercury board has one axis");
        }
        if a == 0 || a > 9 {
            bail!("--axes {a}: expected 1–9");
        }
        cfg.axes = a;
    }
    if !(args.speedup > 0.0 && args.speedup.is_finite()) {
        bail!("--speedup {}: expected a positive number", args.speedup);
    }
    if !(0.0..=1.0).contains(&args.drop_rate) {
        bail!(
            "--drop-rate {}: expected a probability, 0–1",
            args.drop_rate
        );
    }
    if !(args.delay_ms >= 0.0 && args.deaf_after_move_ms >= 0.0) {
        bail!("--delay-ms and --deaf-after-move-ms: expected ≥ 0");
    }
    if !(args.counts_per_deg > 0.0 && args.counts_per_deg.is_finite()) {
        bail!(
            "--counts-per-deg {}: expected a positive number",
            args.counts_per_deg
        );
    }
    cfg.counts_per_deg = args.counts_per_deg;
    cfg.seed = args.seed;
    cfg.speedup = args.speedup;
    cfg.faults = FaultConfig {
        drop_rate: args.drop_rate,
        delay_s: args.delay_ms / 1e3,
        error_1024_on_move: args.error_1024_on_move,
        disconnect_after_lines: args.disconnect_after_lines,
        mercury_deaf_after_move_s: args.deaf_after_move_ms / 1e3,
    };
    let dialect = match cfg.dialect {
        Dialect::Gcs2 => "GCS 2.0",
        Dialect::Mercury => "Mercury native",
    };
    let (devices, axes) = (cfg.devices, cfg.axes);
    let shared = Arc::new(Mutex::new(Emulator::new(cfg)));
    let mut out = std::io::stdout();
    // Held for as long as the process runs.
    let _server: Box<dyn std::any::Any> = if let Some(a) = &args.tcp {
        let addr: std::net::SocketAddr = a
            .parse()
            .with_context(|| format!("--tcp {a}: expected an address such as 127.0.0.1:50000"))?;
        let s = emulator::serve_tcp(shared, addr).with_context(|| format!("--tcp {a}"))?;
        writeln!(
            out,
            "stage-emulator: {dialect}, {devices} device(s) × {axes} axis/axes, listening on tcp {}",
            s.addr
        )?;
        Box::new(s)
    } else {
        let s = emulator::serve_pty(shared).context("--pty: cannot open a pseudo-terminal")?;
        writeln!(
            out,
            "stage-emulator: {dialect}, {devices} device(s) × {axes} axis/axes, on pty {}",
            s.path
        )?;
        Box::new(s)
    };
    out.flush()?;
    loop {
        std::thread::park();
    }
}
