//! One byte link to a controller: serial, TCP or in memory, blocking, with timeouts.
//!
//! A [`Port`] moves bytes; a [`Link`] on top of it frames replies (read until a dialect's
//! end-of-reply rule says a reply is whole), logs every message at debug level, drops stale
//! input before each command, and reopens a port whose connection dropped.

use std::io::{self, Read, Write};
use std::net::{TcpStream, ToSocketAddrs};
use std::time::{Duration, Instant};

use sunline_hal::ErrorKind;

use crate::LabError;

/// Longest reply a link accepts before calling it garbage (no PI reply comes near).
pub const MAX_REPLY: usize = 64 * 1024;

/// A byte pipe to a device.
pub trait Port: Send {
    /// Writes all of `bytes`.
    ///
    /// # Errors
    /// The OS's error.
    fn write_all(&mut self, bytes: &[u8]) -> io::Result<()>;
    /// Reads what is there, waiting at most `timeout` for the first byte. `Ok(0)` means the
    /// other end closed the connection; a timeout is `ErrorKind::TimedOut` or `WouldBlock`.
    ///
    /// # Errors
    /// The OS's error.
    fn read(&mut self, buf: &mut [u8], timeout: Duration) -> io::Result<usize>;
    /// Opens the connection again after it dropped.
    ///
    /// # Errors
    /// The OS's error.
    fn reopen(&mut self) -> io::Result<()>;
    /// Where it leads, for messages and the campaign record (`tcp 127.0.0.1:50000`).
    fn describe(&self) -> String;
}

/// A TCP connection (PI's controllers listen on port 50000).
#[derive(Debug)]
pub struct TcpPort {
    address: String,
    stream: Option<TcpStream>,
    connect_timeout: Duration,
}

impl TcpPort {
    /// Connects to `address` (`host:port`).
    ///
    /// # Errors
    /// If the address does not resolve or nothing accepts the connection in `connect_timeout`.
    pub fn connect(address: &str, connect_timeout: Duration) -> io::Result<Self> {
        let mut p = Self {
            address: address.to_string(),
            stream: None,
            connect_timeout,
        };
        p.reopen()?;
        Ok(p)
    }
}

impl Port for TcpPort {
    fn write_all(&mut self, bytes: &[u8]) -> io::Result<()> {
        let s = self
            .stream
            .as_mut()
            .ok_or_else(|| io::Error::from(io::ErrorKind::NotConnected))?;
        s.write_all(bytes)?;
        s.flush()
    }
    fn read(&mut self, buf: &mut [u8], timeout: Duration) -> io::Result<usize> {
        let s = self
            .stream
            .as_mut()
            .ok_or_else(|| io::Error::from(io::ErrorKind::NotConnected))?;
        s.set_read_timeout(Some(timeout.max(Duration::from_micros(1))))?;
        s.read(buf)
    }
    fn reopen(&mut self) -> io::Result<()> {
        self.stream = None;
        let mut last = io::Error::new(io::ErrorKind::NotFound, "the address did not resolve");
        for a in self.address.to_socket_addrs()? {
            match TcpStream::connect_timeout(&a, self.connect_timeout) {
                Ok(s) => {
                    s.set_nodelay(true)?;
                    self.stream = Some(s);
                    return Ok(());
                }
                Err(e) => last = e,
            }
        }
        Err(last)
    }
    fn describe(&self) -> String {
        format!("tcp {}", self.address)
    }
}

/// A serial port (RS-232 or USB-serial): 8 data bits, no parity, 1 stop bit, no handshake.
pub struct SerialPort {
    path: String,
    baud: u32,
    port: Option<Box<dyn serialport::SerialPort>>,
}

impl std::fmt::Debug for SerialPort {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SerialPort")
            .field("path", &self.path)
            .field("baud", &self.baud)
            .finish_non_exhaustive()
    }
}

impl SerialPort {
    /// Opens `path` (`/dev/ttyUSB0`, a pty's path) at `baud`.
    ///
    /// # Errors
    /// If the port cannot be opened or set up.
    pub fn open(path: &str, baud: u32) -> io::Result<Self> {
        let mut p = Self {
            path: path.to_string(),
            baud,
            port: None,
        };
        p.reopen()?;
        Ok(p)
    }
}

impl Port for SerialPort {
    fn write_all(&mut self, bytes: &[u8]) -> io::Result<()> {
        let p = self
            .port
            .as_mut()
            .ok_or_else(|| io::Error::from(io::ErrorKind::NotConnected))?;
        p.write_all(bytes)?;
        p.flush()
    }
    fn read(&mut self, buf: &mut [u8], timeout: Duration) -> io::Result<usize> {
        let p = self
            .port
            .as_mut()
            .ok_or_else(|| io::Error::from(io::ErrorKind::NotConnected))?;
        p.set_timeout(timeout.max(Duration::from_millis(1)))
            .map_err(io::Error::other)?;
        p.read(buf)
    }
    fn reopen(&mut self) -> io::Result<()> {
        self.port = None;
        let p = serialport::new(&self.path, self.baud)
            .data_bits(serialport::DataBits::Eight)
            .parity(serialport::Parity::None)
            .stop_bits(serialport::StopBits::One)
            .flow_control(serialport::FlowControl::None)
            .timeout(Duration::from_millis(100))
            .open()
            .map_err(io::Error::other)?;
        self.port = Some(p);
        Ok(())
    }
    fn describe(&self) -> String {
        format!("serial {} at {} baud", self.path, self.baud)
    }
}

/// What closes a reply: a dialect's end-of-reply rule over the bytes received so far, giving
/// the length of the first whole reply.
pub type Framing = fn(&[u8]) -> Option<usize>;

/// A framed, logged, self-healing link over a [`Port`].
pub struct Link {
    port: Box<dyn Port>,
    name: String,
    pending: Vec<u8>,
    timeout: Duration,
    broken: bool,
    /// A reply timed out: its late tail may still come, and must not pass for the next one.
    late: bool,
}

impl std::fmt::Debug for Link {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Link").field("port", &self.name).finish()
    }
}

impl Link {
    /// A link over `port` whose replies must arrive within `timeout`.
    pub fn new(port: Box<dyn Port>, timeout: Duration) -> Self {
        Self {
            name: port.describe(),
            port,
            pending: Vec::new(),
            timeout,
            broken: false,
            late: false,
        }
    }

    /// Sets the reply timeout.
    pub fn set_timeout(&mut self, timeout: Duration) {
        self.timeout = timeout;
    }

    /// Where it leads.
    pub fn describe(&self) -> &str {
        &self.name
    }

    /// The reply timeout.
    pub fn timeout(&self) -> Duration {
        self.timeout
    }

    fn error(&self, kind: ErrorKind, what: impl std::fmt::Display) -> LabError {
        LabError::new(kind, format!("{}: {what}", self.name))
    }

    fn io_error(&mut self, doing: &str, e: &io::Error) -> LabError {
        use io::ErrorKind as K;
        match e.kind() {
            K::TimedOut | K::WouldBlock => {
                self.error(ErrorKind::Timeout, format!("no reply in time {doing}"))
            }
            _ => {
                self.broken = true;
                self.error(ErrorKind::Disconnected, format!("{doing}: {e}"))
            }
        }
    }

    /// Reopens the port if an earlier call found the connection dropped.
    fn heal(&mut self) -> Result<(), LabError> {
        if self.broken {
            log::info!("{}: reconnecting", self.name);
            self.port.reopen().map_err(|e| {
                self.error(ErrorKind::Disconnected, format!("cannot reconnect: {e}"))
            })?;
            self.broken = false;
            self.pending.clear();
        }
        Ok(())
    }

    /// Drops whatever the device sent that nobody asked for (the tail of a reply that timed
    /// out), so that it cannot be taken for the next command's reply. After a timeout it
    /// listens for one more timeout's length, so that a late reply is dropped rather than read
    /// as the answer to the next command (a reply later than twice the timeout is the one
    /// case a protocol without sequence numbers cannot tell apart).
    fn drain(&mut self) -> Result<(), LabError> {
        let mut buf = [0u8; 256];
        let mut dropped = std::mem::take(&mut self.pending);
        let wait = if std::mem::take(&mut self.late) {
            self.timeout
        } else {
            Duration::from_micros(1)
        };
        loop {
            match self.port.read(&mut buf, wait) {
                Ok(0) => {
                    self.broken = true;
                    return Err(self.error(ErrorKind::Disconnected, "the connection closed"));
                }
                Ok(n) => dropped.extend_from_slice(&buf[..n]),
                Err(e)
                    if matches!(
                        e.kind(),
                        io::ErrorKind::TimedOut | io::ErrorKind::WouldBlock
                    ) =>
                {
                    break;
                }
                Err(e) => return Err(self.io_error("before a command", &e)),
            }
            if dropped.len() > MAX_REPLY {
                break;
            }
        }
        if !dropped.is_empty() {
            log::debug!("{}: dropped stale input {}", self.name, escape(&dropped));
        }
        Ok(())
    }

    /// Sends `bytes` (after dropping stale input and reconnecting if needed).
    ///
    /// # Errors
    /// [`ErrorKind::Disconnected`] if the connection dropped and cannot be reopened.
    pub fn send(&mut self, bytes: &[u8]) -> Result<(), LabError> {
        self.heal()?;
        self.drain()?;
        log::debug!("{} ← {}", self.name, escape(bytes));
        if let Err(e) = self.port.write_all(bytes) {
            return Err(self.io_error("sending", &e));
        }
        Ok(())
    }

    /// Reads one whole reply, as `framing` delimits it.
    ///
    /// # Errors
    /// [`ErrorKind::Timeout`] if it is not whole within the timeout,
    /// [`ErrorKind::Disconnected`] if the connection closed, [`ErrorKind::Protocol`] if it
    /// grows past [`MAX_REPLY`] without ending.
    pub fn receive(&mut self, framing: Framing) -> Result<Vec<u8>, LabError> {
        let deadline = Instant::now() + self.timeout;
        let mut buf = [0u8; 512];
        loop {
            if let Some(n) = framing(&self.pending) {
                let rest = self.pending.split_off(n);
                let reply = std::mem::replace(&mut self.pending, rest);
                log::debug!("{} → {}", self.name, escape(&reply));
                return Ok(reply);
            }
            if self.pending.len() > MAX_REPLY {
                let n = self.pending.len();
                self.pending.clear();
                return Err(self.error(
                    ErrorKind::Protocol,
                    format!("{n} bytes without the end of a reply"),
                ));
            }
            let now = Instant::now();
            if now >= deadline {
                let got = std::mem::take(&mut self.pending);
                self.late = true;
                return Err(self.error(
                    ErrorKind::Timeout,
                    format!(
                        "no whole reply in {:.3} s (got {})",
                        self.timeout.as_secs_f64(),
                        escape(&got)
                    ),
                ));
            }
            match self.port.read(&mut buf, deadline - now) {
                Ok(0) => {
                    self.broken = true;
                    return Err(self.error(ErrorKind::Disconnected, "the connection closed"));
                }
                Ok(n) => self.pending.extend_from_slice(&buf[..n]),
                Err(e)
                    if matches!(
                        e.kind(),
                        io::ErrorKind::TimedOut | io::ErrorKind::WouldBlock
                    ) => {}
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(e) => return Err(self.io_error("reading", &e)),
            }
        }
    }
}

/// Bytes as a log line: printable ASCII as is, the rest escaped (`\n`, `\x03`).
pub fn escape(bytes: &[u8]) -> String {
    let mut s = String::with_capacity(bytes.len() + 2);
    s.push('"');
    for &b in bytes {
        match b {
            b'\n' => s.push_str("\\n"),
            b'\r' => s.push_str("\\r"),
            b'"' => s.push_str("\\\""),
            b'\\' => s.push_str("\\\\"),
            0x20..=0x7e => s.push(char::from(b)),
            _ => s.push_str(&format!("\\x{b:02x}")),
        }
    }
    s.push('"');
    s
}
