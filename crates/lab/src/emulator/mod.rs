//! A controller emulator: PI rotation-stage controllers speaking GCS 2.0 or the Mercury
//! native set, with Table 1's dynamics, servo and reference state, limits, the error register,
//! and faults that can be injected. It answers in memory (unit tests), on TCP (loopback only)
//! and on a pseudo-terminal (a serial port to any client, pipython's `PISerial` included).

pub mod gcs;
pub mod mercury;
pub mod motion;

use std::collections::VecDeque;
use std::io::{self, Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64;

pub use motion::{Axis, AxisConfig};

use crate::link::Port;

/// Which command set the emulator speaks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dialect {
    /// PI General Command Set 2.0 (C-863.12, C-884, E-861, …).
    Gcs2,
    /// The Mercury native set of the C-862 and of the C-863 in native mode.
    Mercury,
}

/// Faults to inject.
#[derive(Debug, Clone, PartialEq)]
pub struct FaultConfig {
    /// Probability that a reply byte is lost.
    pub drop_rate: f64,
    /// Every reply is sent this late.
    pub delay_s: f64,
    /// The n-th move command (1-based) ends half way with the servo off and error 1024.
    pub error_1024_on_move: Option<u64>,
    /// The connection is closed after this many received lines (TCP and memory).
    pub disconnect_after_lines: Option<u64>,
    /// Mercury: characters arriving this soon after a move command are lost (the C-862's
    /// quirk, after the EPICS driver's notes).
    pub mercury_deaf_after_move_s: f64,
}

impl Default for FaultConfig {
    fn default() -> Self {
        Self {
            drop_rate: 0.0,
            delay_s: 0.0,
            error_1024_on_move: None,
            disconnect_after_lines: None,
            mercury_deaf_after_move_s: 0.0,
        }
    }
}

/// The faults' state.
#[derive(Debug)]
pub struct Faults {
    cfg: FaultConfig,
    rng: Pcg64,
    moves: u64,
    /// See [`FaultConfig::mercury_deaf_after_move_s`].
    pub mercury_deaf_after_move_s: f64,
}

impl Faults {
    fn new(cfg: FaultConfig, seed: u64) -> Self {
        Self {
            mercury_deaf_after_move_s: cfg.mercury_deaf_after_move_s,
            cfg,
            rng: Pcg64::seed_from_u64(seed ^ 0xFA17),
            moves: 0,
        }
    }
    /// Counts a move; whether this one is the move that fails with error 1024.
    pub fn take_1024(&mut self) -> bool {
        self.moves += 1;
        self.cfg.error_1024_on_move == Some(self.moves)
    }
    fn lossy(&mut self, bytes: &mut Vec<u8>) {
        if self.cfg.drop_rate > 0.0 {
            let p = self.cfg.drop_rate;
            bytes.retain(|_| self.rng.random::<f64>() >= p);
        }
    }
}

/// What the emulator is.
#[derive(Debug, Clone, PartialEq)]
pub struct EmulatorConfig {
    /// Its command set.
    pub dialect: Dialect,
    /// GCS: controllers on the line (device numbers 1…); Mercury: boards (addresses 0…).
    pub devices: usize,
    /// GCS: axes per controller (Mercury boards have one).
    pub axes: usize,
    /// The stages.
    pub axis: AxisConfig,
    /// Mercury: encoder counts per degree (the stage's, from its data sheet).
    pub counts_per_deg: f64,
    /// Emulated time runs this many times faster than the wall clock (tests: 100).
    pub speedup: f64,
    /// Seed of the stages' arrival errors and of the faults.
    pub seed: u64,
    /// Faults to inject.
    pub faults: FaultConfig,
}

impl EmulatorConfig {
    /// One GCS 2.0 controller with two axes, Table 1's stages, in real time.
    pub fn gcs2() -> Self {
        Self {
            dialect: Dialect::Gcs2,
            devices: 1,
            axes: 2,
            axis: AxisConfig::paper(),
            counts_per_deg: 10_000.0,
            speedup: 1.0,
            seed: 1,
            faults: FaultConfig::default(),
        }
    }
    /// Two Mercury boards (addresses 0 and 1), one axis each.
    pub fn mercury() -> Self {
        Self {
            dialect: Dialect::Mercury,
            devices: 2,
            axes: 1,
            ..Self::gcs2()
        }
    }
}

#[derive(Debug)]
enum Bus {
    Gcs(gcs::GcsBus),
    Mercury(mercury::MercuryBus),
}

/// The emulated controllers and their clock.
#[derive(Debug)]
pub struct Emulator {
    cfg: EmulatorConfig,
    bus: Bus,
    faults: Faults,
    start: Instant,
    lines: u64,
}

impl Emulator {
    /// Powers up `cfg`'s controllers.
    pub fn new(cfg: EmulatorConfig) -> Self {
        let bus = match cfg.dialect {
            Dialect::Gcs2 => Bus::Gcs(gcs::GcsBus::new(
                cfg.devices.max(1),
                cfg.axes.max(1),
                cfg.axis,
                cfg.seed,
            )),
            Dialect::Mercury => Bus::Mercury(mercury::MercuryBus::new(
                cfg.devices.clamp(1, 16),
                cfg.counts_per_deg,
                cfg.axis,
                cfg.seed,
            )),
        };
        Self {
            faults: Faults::new(cfg.faults.clone(), cfg.seed),
            cfg,
            bus,
            start: Instant::now(),
            lines: 0,
        }
    }

    /// Its configuration.
    pub fn config(&self) -> &EmulatorConfig {
        &self.cfg
    }

    /// Emulated time, s.
    pub fn now(&self) -> f64 {
        self.start.elapsed().as_secs_f64() * self.cfg.speedup
    }

    /// Takes bytes from a client; returns the reply bytes (after injected losses).
    pub fn feed(&mut self, input: &[u8]) -> Vec<u8> {
        let now = self.now();
        let term = match self.cfg.dialect {
            Dialect::Gcs2 => b'\n',
            Dialect::Mercury => b'\r',
        };
        self.lines += input.iter().filter(|&&b| b == term).count() as u64;
        let mut out = Vec::new();
        match &mut self.bus {
            Bus::Gcs(b) => b.feed(input, now, &mut self.faults, &mut out),
            Bus::Mercury(b) => b.feed(input, now, &self.faults, &mut out),
        }
        self.faults.lossy(&mut out);
        out
    }

    /// Whether the injected disconnection is due.
    fn hang_up(&mut self) -> bool {
        match self.cfg.faults.disconnect_after_lines {
            Some(n) if self.lines >= n => {
                // Once: the client reconnects and goes on.
                self.cfg.faults.disconnect_after_lines = None;
                true
            }
            _ => false,
        }
    }

    /// The axes, in order (GCS: controller by controller; Mercury: board by board).
    pub fn axes_mut(&mut self) -> Vec<&mut Axis> {
        match &mut self.bus {
            Bus::Gcs(b) => b
                .controllers
                .iter_mut()
                .flat_map(|c| c.axes.iter_mut().map(|(_, a)| a))
                .collect(),
            Bus::Mercury(b) => b.boards.iter_mut().map(|x| &mut x.axis).collect(),
        }
    }

    /// Axis `k`'s read-back in the controller's frame now, degrees (what `POS?` says).
    pub fn position_deg(&mut self, k: usize) -> Option<f64> {
        let now = self.now();
        self.axes_mut().into_iter().nth(k).map(|a| a.position(now))
    }
}

/// An emulator shared by the threads that serve it.
pub type Shared = Arc<Mutex<Emulator>>;

/// Locks a shared emulator (a panic in another thread leaves it usable).
pub fn lock(e: &Shared) -> MutexGuard<'_, Emulator> {
    e.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// A [`Port`] straight into an emulator, no socket: for unit tests.
#[derive(Debug)]
pub struct MemoryPort {
    emulator: Shared,
    out: VecDeque<u8>,
    ready_at: Instant,
    closed: bool,
}

impl MemoryPort {
    /// A port into `emulator`.
    pub fn new(emulator: Shared) -> Self {
        Self {
            emulator,
            out: VecDeque::new(),
            ready_at: Instant::now(),
            closed: false,
        }
    }
}

impl Port for MemoryPort {
    fn write_all(&mut self, bytes: &[u8]) -> io::Result<()> {
        if self.closed {
            return Err(io::ErrorKind::BrokenPipe.into());
        }
        let mut e = lock(&self.emulator);
        let reply = e.feed(bytes);
        let delay = e.cfg.faults.delay_s;
        if e.hang_up() {
            self.closed = true;
        }
        drop(e);
        if !reply.is_empty() {
            self.ready_at = Instant::now() + crate::seconds(delay);
            self.out.extend(reply);
        }
        Ok(())
    }
    fn read(&mut self, buf: &mut [u8], timeout: Duration) -> io::Result<usize> {
        if self.out.is_empty() {
            if self.closed {
                return Ok(0);
            }
            // Nothing will come without a command: a synchronous peer.
            std::thread::sleep(timeout.min(Duration::from_millis(1)));
            return Err(io::ErrorKind::TimedOut.into());
        }
        let now = Instant::now();
        if now < self.ready_at {
            let wait = self.ready_at - now;
            if wait > timeout {
                std::thread::sleep(timeout);
                return Err(io::ErrorKind::TimedOut.into());
            }
            std::thread::sleep(wait);
        }
        let n = buf.len().min(self.out.len());
        for (b, x) in buf.iter_mut().zip(self.out.drain(..n)) {
            *b = x;
        }
        Ok(n)
    }
    fn reopen(&mut self) -> io::Result<()> {
        self.closed = false;
        self.out.clear();
        Ok(())
    }
    fn describe(&self) -> String {
        "emulator (in memory)".into()
    }
}

/// A running TCP server; dropping it stops it.
#[derive(Debug)]
pub struct TcpServer {
    /// The address it listens on.
    pub addr: SocketAddr,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Drop for TcpServer {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        let _ = TcpStream::connect(self.addr);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Serves `emulator` on TCP at `addr`, which must be a loopback address (port 0 picks one).
///
/// # Errors
/// If `addr` is not loopback or cannot be bound.
pub fn serve_tcp(emulator: Shared, addr: SocketAddr) -> io::Result<TcpServer> {
    if !addr.ip().is_loopback() {
        return Err(io::Error::new(
            io::ErrorKind::PermissionDenied,
            format!("{addr}: the emulator listens on loopback only (127.0.0.1 or ::1)"),
        ));
    }
    let listener = TcpListener::bind(addr)?;
    let addr = listener.local_addr()?;
    let stop = Arc::new(AtomicBool::new(false));
    let s = Arc::clone(&stop);
    let thread = std::thread::spawn(move || {
        for conn in listener.incoming() {
            if s.load(Ordering::SeqCst) {
                break;
            }
            let Ok(conn) = conn else { continue };
            let e = Arc::clone(&emulator);
            let s = Arc::clone(&s);
            std::thread::spawn(move || {
                let peer = conn.peer_addr().map(|a| a.to_string()).unwrap_or_default();
                log::info!("emulator: client {peer} connected");
                let _ = conn.set_nodelay(true);
                let _ = conn.set_read_timeout(Some(Duration::from_millis(50)));
                let mut reader = conn;
                let mut writer = match reader.try_clone() {
                    Ok(w) => w,
                    Err(_) => return,
                };
                let r = serve_stream(&e, &mut reader, &mut writer, &s);
                log::info!("emulator: client {peer} gone ({r:?})");
            });
        }
    });
    Ok(TcpServer {
        addr,
        stop,
        thread: Some(thread),
    })
}

/// Answers one client on a byte stream until it closes, the emulator hangs up, or `stop`.
fn serve_stream(
    e: &Shared,
    reader: &mut dyn Read,
    writer: &mut dyn Write,
    stop: &AtomicBool,
) -> io::Result<()> {
    let mut buf = [0u8; 1024];
    while !stop.load(Ordering::SeqCst) {
        let n = match reader.read(&mut buf) {
            Ok(0) => return Ok(()),
            Ok(n) => n,
            Err(x)
                if matches!(
                    x.kind(),
                    io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut
                ) =>
            {
                continue;
            }
            Err(x) if x.kind() == io::ErrorKind::Interrupted => continue,
            Err(x) => return Err(x),
        };
        log::debug!("emulator ← {}", crate::link::escape(&buf[..n]));
        let (reply, delay, hang_up) = {
            let mut g = lock(e);
            let r = g.feed(&buf[..n]);
            let d = g.cfg.faults.delay_s;
            (r, d, g.hang_up())
        };
        if !reply.is_empty() {
            if delay > 0.0 {
                std::thread::sleep(crate::seconds(delay));
            }
            log::debug!("emulator → {}", crate::link::escape(&reply));
            writer.write_all(&reply)?;
            writer.flush()?;
        }
        if hang_up {
            log::info!("emulator: hanging up (injected fault)");
            return Ok(());
        }
    }
    Ok(())
}

/// A pseudo-terminal the emulator answers on; its path is what a client opens as a serial port.
pub struct PtyServer {
    /// The path of the pty's client side (`/dev/pts/N`).
    pub path: String,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
    // Held open so that the path stays valid while clients come and go.
    _client_side: serialport::TTYPort,
}

impl std::fmt::Debug for PtyServer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PtyServer")
            .field("path", &self.path)
            .finish_non_exhaustive()
    }
}

impl Drop for PtyServer {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Serves `emulator` on a new pseudo-terminal.
///
/// # Errors
/// If no pty can be had.
pub fn serve_pty(emulator: Shared) -> io::Result<PtyServer> {
    use serialport::SerialPort as _;
    let (mut master, client) = serialport::TTYPort::pair().map_err(io::Error::other)?;
    let path = client
        .name()
        .ok_or_else(|| io::Error::other("the pty has no path"))?;
    master
        .set_timeout(Duration::from_millis(50))
        .map_err(io::Error::other)?;
    let stop = Arc::new(AtomicBool::new(false));
    let s = Arc::clone(&stop);
    let thread = std::thread::spawn(move || {
        let mut writer = match master.try_clone_native() {
            Ok(w) => w,
            Err(_) => return,
        };
        while !s.load(Ordering::SeqCst) {
            // A pty whose client closed reads as an error until the next client opens it.
            match serve_stream(&emulator, &mut master, &mut writer, &s) {
                Ok(()) => {}
                Err(_) => std::thread::sleep(Duration::from_millis(20)),
            }
        }
    });
    Ok(PtyServer {
        path,
        stop,
        thread: Some(thread),
        _client_side: client,
    })
}
