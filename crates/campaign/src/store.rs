//! The campaign store: one SQLite file per campaign.
//!
//! Crash safety comes from SQLite's write-ahead log and from one transaction per pointing:
//! a pointing's row turns `done` in the same transaction that inserts its acquisitions, so
//! a process killed at any moment leaves either the whole pointing or none of it. A resumed
//! run redoes the first pointing that is not `done`, from the move on.
//!
//! ## Schema (version [`SCHEMA_VERSION`])
//! - `meta(key, value)`: `schema_version`, `software`, `created_utc`, `plan_file`,
//!   `plan_toml` (the file as written), `plan_json` (the validated plan), `sensor`,
//!   `sensor_config` (the resolved sensor and facility configuration), `seed`,
//!   `pixel_pitch_um`, `frame_size` (`WxH`).
//! - `run(id, started_utc, finished_utc, outcome, software, stage_alpha_id, stage_beta_id,
//!   camera_id)`: every invocation, with the hardware's identification.
//! - `pointing(id, set_name, set_index, alpha_cmd_deg, beta_cmd_deg, acquisitions, status,
//!   reason, attempts, run_id, alpha_rb_deg, beta_rb_deg, exposure_s, exposure_frames,
//!   temperature_c, window_x0, window_y0, window_width, window_height, finished_utc)`: one
//!   row per planned pointing, `pending` until it is `done` or `failed` (with the reason).
//! - `acquisition(id, pointing_id, n, time_unix_s, sequence, exposure_s, x0, y0, width,
//!   height, pixels, spots, frame_flags, spot_flags, x_px, y_px, sigma_x_px, sigma_y_px,
//!   flux_dn, peak_dn, snr, method, background_dn, background_sigma_dn)`: `pixels` is the
//!   window, row-major, `u16` little-endian (`numpy.frombuffer(b, '<u2')`); `(x0, y0)` its
//!   corner in the full frame; the centroid in full-frame pixels (DESIGN.md: pixel centres at
//!   integers), `NULL` where no spot was measured.
//! - `detector_correction(id, width, height, scalars, summary, maps)`, if the campaign made
//!   a dark and flat correction ([`Store::set_correction`]): the centroids were measured on
//!   corrected frames; `pixels` stay raw.

use std::path::{Path, PathBuf};

use rusqlite::{Connection, OptionalExtension, params};

use crate::correction::FrameCorrection;
use crate::plan::Pointing;

/// The schema's version; a store of another version is refused, not guessed at.
pub const SCHEMA_VERSION: i64 = 1;

/// An error of the store, naming its file.
#[derive(Debug, thiserror::Error)]
#[error("{path}: {message}")]
pub struct StoreError {
    /// The store file.
    pub path: PathBuf,
    /// What went wrong.
    pub message: String,
}

/// The state of a pointing in the store.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Status {
    /// Not measured yet.
    Pending,
    /// Measured: its acquisitions are stored.
    Done,
    /// Given up on; the reason is stored.
    Failed,
}

impl Status {
    /// Its name in the store.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Pending => "pending",
            Self::Done => "done",
            Self::Failed => "failed",
        }
    }
    fn parse(s: &str) -> Option<Self> {
        match s {
            "pending" => Some(Self::Pending),
            "done" => Some(Self::Done),
            "failed" => Some(Self::Failed),
            _ => None,
        }
    }
}

/// A run (one invocation of the runner) as the store holds it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunRow {
    /// Its id.
    pub id: i64,
    /// When it started (UTC, ISO 8601).
    pub started_utc: String,
    /// When it ended, if it did.
    pub finished_utc: Option<String>,
    /// How it ended.
    pub outcome: Option<String>,
    /// What stage α, stage β and the camera said they were.
    pub ids: [String; 3],
}

/// A pointing as the store holds it.
#[derive(Debug, Clone, PartialEq)]
pub struct PointingRow {
    /// Its id: the visiting order, from 0.
    pub id: i64,
    /// The planned pointing.
    pub pointing: Pointing,
    /// Its status.
    pub status: Status,
    /// Why it failed.
    pub reason: Option<String>,
    /// Attempts made.
    pub attempts: u32,
    /// Stage read-back, ° (α, β).
    pub readback_deg: Option<(f64, f64)>,
    /// Exposure used, s.
    pub exposure_s: Option<f64>,
    /// Detector temperature, °C.
    pub temperature_c: Option<f64>,
    /// The window its acquisitions were read in (x0, y0, width, height).
    pub window: Option<[u32; 4]>,
}

/// The measured centroid of one acquisition.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Measured {
    /// Spots found in the window.
    pub spots: u32,
    /// Frame flags (bits of `sunline_core::Flags`).
    pub frame_flags: u32,
    /// The spot's flags.
    pub spot_flags: u32,
    /// The spot, if one was measured: x, y, σx, σy (full-frame px), flux, peak (DN), SNR.
    pub spot: Option<[f64; 7]>,
    /// The estimator that gave the centre (`fit`, `iwc`, `com`).
    pub method: Option<&'static str>,
    /// Background level and noise, DN.
    pub background: (f64, f64),
}

/// One acquisition to store.
#[derive(Debug, Clone, PartialEq)]
pub struct Acquisition {
    /// Its number at the pointing, from 0.
    pub n: u32,
    /// When it was taken, Unix seconds.
    pub time_unix_s: f64,
    /// The camera's frame counter.
    pub sequence: u64,
    /// Exposure, s.
    pub exposure_s: f64,
    /// The window: x0, y0, width, height.
    pub window: [u32; 4],
    /// Its pixels.
    pub pixels: Vec<u16>,
    /// The centroid.
    pub measured: Measured,
}

/// What a finished pointing records besides its acquisitions.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PointingResult {
    /// Attempts it took.
    pub attempts: u32,
    /// Stage read-back, rad (α, β).
    pub readback_rad: (f64, f64),
    /// Exposure, s.
    pub exposure_s: f64,
    /// Frames spent on choosing the exposure and finding the spot.
    pub exposure_frames: u32,
    /// Detector temperature, °C.
    pub temperature_c: Option<f64>,
    /// The window (x0, y0, width, height).
    pub window: [u32; 4],
}

/// Counts per status.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Progress {
    /// Pointings planned.
    pub total: u64,
    /// Done.
    pub done: u64,
    /// Failed.
    pub failed: u64,
    /// Acquisitions stored.
    pub acquisitions: u64,
}

/// Identification written into the store when it is created.
#[derive(Debug, Clone, Default)]
pub struct Provenance {
    /// The plan's file name.
    pub plan_file: String,
    /// The plan as written.
    pub plan_toml: String,
    /// The validated plan (JSON).
    pub plan_json: String,
    /// The sensor file's origin (preset name or path).
    pub sensor: String,
    /// The resolved sensor and facility configuration.
    pub sensor_config: String,
    /// The run seed.
    pub seed: u64,
    /// The detector's pixel pitch, m (a calibration turns pixels into metres with it).
    pub pixel_pitch_m: f64,
}

/// An open campaign store.
#[derive(Debug)]
pub struct Store {
    conn: Connection,
    path: PathBuf,
}

const SCHEMA: &str = "
CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE run (
    id INTEGER PRIMARY KEY,
    started_utc TEXT NOT NULL,
    finished_utc TEXT,
    outcome TEXT,
    software TEXT NOT NULL,
    stage_alpha_id TEXT,
    stage_beta_id TEXT,
    camera_id TEXT
);
CREATE TABLE pointing (
    id INTEGER PRIMARY KEY,
    set_name TEXT NOT NULL,
    set_index INTEGER NOT NULL,
    alpha_cmd_deg REAL NOT NULL,
    beta_cmd_deg REAL NOT NULL,
    acquisitions INTEGER NOT NULL,
    status TEXT NOT NULL CHECK (status IN ('pending', 'done', 'failed')),
    reason TEXT,
    attempts INTEGER NOT NULL DEFAULT 0,
    run_id INTEGER REFERENCES run(id),
    alpha_rb_deg REAL,
    beta_rb_deg REAL,
    exposure_s REAL,
    exposure_frames INTEGER,
    temperature_c REAL,
    window_x0 INTEGER,
    window_y0 INTEGER,
    window_width INTEGER,
    window_height INTEGER,
    finished_utc TEXT,
    UNIQUE (set_name, set_index)
);
CREATE TABLE acquisition (
    id INTEGER PRIMARY KEY,
    pointing_id INTEGER NOT NULL REFERENCES pointing(id),
    n INTEGER NOT NULL,
    time_unix_s REAL NOT NULL,
    sequence INTEGER NOT NULL,
    exposure_s REAL NOT NULL,
    x0 INTEGER NOT NULL,
    y0 INTEGER NOT NULL,
    width INTEGER NOT NULL,
    height INTEGER NOT NULL,
    pixels BLOB NOT NULL,
    spots INTEGER NOT NULL,
    frame_flags INTEGER NOT NULL,
    spot_flags INTEGER NOT NULL,
    x_px REAL,
    y_px REAL,
    sigma_x_px REAL,
    sigma_y_px REAL,
    flux_dn REAL,
    peak_dn REAL,
    snr REAL,
    method TEXT,
    background_dn REAL NOT NULL,
    background_sigma_dn REAL NOT NULL,
    UNIQUE (pointing_id, n)
);
";

impl Store {
    fn err(&self, e: impl std::fmt::Display) -> StoreError {
        StoreError {
            path: self.path.clone(),
            message: e.to_string(),
        }
    }

    /// A connection to the store at `path`. The runner (`create`) sets the file's page size
    /// and journal mode, which persist in it; a reader only reads them, since changing a
    /// journal mode takes the file's exclusive lock, and a reader that tried while a runner
    /// was creating the store (`campaign status` at a run's start) failed one or the other
    /// with "database is locked".
    fn connect(path: &Path, create: bool) -> Result<Connection, StoreError> {
        let e = |m: String| StoreError {
            path: path.to_path_buf(),
            message: m,
        };
        let conn = Connection::open(path).map_err(|x| e(format!("cannot open: {x}")))?;
        // A reader (`campaign status` during a run) and the runner may meet on a lock.
        conn.busy_timeout(std::time::Duration::from_secs(10))
            .map_err(|x| e(format!("cannot set up SQLite: {x}")))?;
        // 32 KiB pages hold fifteen 32 × 32 windows each (4 KiB pages would hold one 2 KiB
        // window and waste the rest); WAL with synchronous = NORMAL survives a killed process
        // (not a power cut between checkpoints) at a fraction of FULL's cost.
        let setup = if create {
            "PRAGMA page_size = 32768; PRAGMA journal_mode = WAL; \
             PRAGMA synchronous = NORMAL; PRAGMA foreign_keys = ON;"
        } else {
            "PRAGMA synchronous = NORMAL; PRAGMA foreign_keys = ON;"
        };
        conn.execute_batch(setup)
            .map_err(|x| e(format!("cannot set up SQLite: {x}")))?;
        Ok(conn)
    }

    /// Creates a new store for `pointings`, or opens an existing one made by the same plan.
    ///
    /// # Errors
    /// A store made by another plan, of another schema version, or not a campaign store.
    pub fn create_or_open(
        path: &Path,
        provenance: &Provenance,
        pointings: &[Pointing],
    ) -> Result<(Self, bool), StoreError> {
        let mut s = Self {
            conn: Self::connect(path, true)?,
            path: path.to_path_buf(),
        };
        // The schema is created in one transaction: a store killed before it committed has no
        // table at all, and is started afresh.
        let tables: i64 = s
            .conn
            .query_row("SELECT COUNT(*) FROM sqlite_master", [], |r| r.get(0))
            .map_err(|e| s.err(format!("not an SQLite file? {e}")))?;
        if tables > 0 {
            s.check_version()?;
            let stored = s.meta("plan_json")?.unwrap_or_default();
            if stored != provenance.plan_json {
                return Err(s.err(format!(
                    "this store was made by another plan (or another version of {}); \
                     resume it with the plan it was made by, or give a new --db",
                    provenance.plan_file
                )));
            }
            let seed = s.meta("seed")?.unwrap_or_default();
            if seed != provenance.seed.to_string() {
                return Err(s.err(format!(
                    "this store was made with seed {seed}, not {}",
                    provenance.seed
                )));
            }
            return Ok((s, true));
        }
        let tx = s.conn.transaction().map_err(|e| s_err(path, e))?;
        tx.execute_batch(SCHEMA).map_err(|e| s_err(path, e))?;
        {
            let mut m = tx
                .prepare("INSERT INTO meta (key, value) VALUES (?1, ?2)")
                .map_err(|e| s_err(path, e))?;
            for (k, v) in [
                ("schema_version", SCHEMA_VERSION.to_string()),
                ("software", software()),
                ("created_utc", utc_now()),
                ("plan_file", provenance.plan_file.clone()),
                ("plan_toml", provenance.plan_toml.clone()),
                ("plan_json", provenance.plan_json.clone()),
                ("sensor", provenance.sensor.clone()),
                ("sensor_config", provenance.sensor_config.clone()),
                ("seed", provenance.seed.to_string()),
                (
                    "pixel_pitch_um",
                    format!("{:?}", provenance.pixel_pitch_m * 1e6),
                ),
            ] {
                m.execute(params![k, v]).map_err(|e| s_err(path, e))?;
            }
            let mut p = tx
                .prepare(
                    "INSERT INTO pointing (id, set_name, set_index, alpha_cmd_deg, beta_cmd_deg, \
                     acquisitions, status) VALUES (?1, ?2, ?3, ?4, ?5, ?6, 'pending')",
                )
                .map_err(|e| s_err(path, e))?;
            for (i, q) in pointings.iter().enumerate() {
                p.execute(params![
                    i64::try_from(i).unwrap_or(i64::MAX),
                    q.set,
                    q.index,
                    q.alpha_deg,
                    q.beta_deg,
                    q.acquisitions
                ])
                .map_err(|e| s_err(path, e))?;
            }
        }
        tx.commit().map_err(|e| s_err(path, e))?;
        Ok((s, false))
    }

    /// Opens an existing store to read it.
    ///
    /// # Errors
    /// A missing file, or not a campaign store of this schema version.
    pub fn open(path: &Path) -> Result<Self, StoreError> {
        if !path.exists() {
            return Err(StoreError {
                path: path.to_path_buf(),
                message: "no such campaign store".into(),
            });
        }
        let s = Self {
            conn: Self::connect(path, false)?,
            path: path.to_path_buf(),
        };
        s.check_version()?;
        Ok(s)
    }

    fn check_version(&self) -> Result<(), StoreError> {
        let v = self
            .meta("schema_version")
            .map_err(|_| self.err("not a sunline campaign store (no meta table)"))?;
        match v.as_deref().map(str::parse::<i64>) {
            Some(Ok(SCHEMA_VERSION)) => Ok(()),
            Some(Ok(n)) => Err(self.err(format!(
                "schema version {n}; this sunline reads version {SCHEMA_VERSION}"
            ))),
            _ => Err(self.err("not a sunline campaign store (no schema_version)")),
        }
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// A `meta` value.
    ///
    /// # Errors
    /// SQLite errors.
    pub fn meta(&self, key: &str) -> Result<Option<String>, StoreError> {
        self.conn
            .query_row("SELECT value FROM meta WHERE key = ?1", [key], |r| r.get(0))
            .optional()
            .map_err(|e| self.err(e))
    }

    /// Sets a `meta` value.
    ///
    /// # Errors
    /// SQLite errors.
    pub fn set_meta(&mut self, key: &str, value: &str) -> Result<(), StoreError> {
        self.conn
            .execute(
                "INSERT OR REPLACE INTO meta (key, value) VALUES (?1, ?2)",
                params![key, value],
            )
            .map_err(|e| self.err(e))?;
        Ok(())
    }

    /// Stores the detector's dark and flat correction (replacing any), in
    /// `detector_correction(id = 1, width, height, scalars, summary, maps)`: `maps` are three
    /// little-endian f32 maps of the frame (offset DN, dark rate DN/s, 1/response), `scalars`
    /// and `summary` JSON. The table is made when first needed, so stores written before it
    /// existed still open.
    ///
    /// # Errors
    /// SQLite errors.
    pub fn set_correction(&mut self, c: &FrameCorrection) -> Result<(), StoreError> {
        let scalars = serde_json::to_string(&c.scalars()).map_err(|e| self.err(e))?;
        let summary = serde_json::to_string(&c.summary).map_err(|e| self.err(e))?;
        self.conn
            .execute_batch(
                "CREATE TABLE IF NOT EXISTS detector_correction (
                    id INTEGER PRIMARY KEY CHECK (id = 1),
                    width INTEGER NOT NULL,
                    height INTEGER NOT NULL,
                    scalars TEXT NOT NULL,
                    summary TEXT NOT NULL,
                    maps BLOB NOT NULL)",
            )
            .map_err(|e| self.err(e))?;
        self.conn
            .execute(
                "INSERT OR REPLACE INTO detector_correction \
                 (id, width, height, scalars, summary, maps) VALUES (1, ?1, ?2, ?3, ?4, ?5)",
                params![c.width, c.height, scalars, summary, c.maps_to_bytes()],
            )
            .map_err(|e| self.err(e))?;
        Ok(())
    }

    /// The detector's dark and flat correction, if the store has one.
    ///
    /// # Errors
    /// SQLite errors, or a stored correction that does not parse.
    pub fn correction(&self) -> Result<Option<FrameCorrection>, StoreError> {
        let exists: Option<i64> = self
            .conn
            .query_row(
                "SELECT 1 FROM sqlite_master WHERE type = 'table' AND name = 'detector_correction'",
                [],
                |r| r.get(0),
            )
            .optional()
            .map_err(|e| self.err(e))?;
        if exists.is_none() {
            return Ok(None);
        }
        let row: Option<(u32, u32, String, String, Vec<u8>)> = self
            .conn
            .query_row(
                "SELECT width, height, scalars, summary, maps FROM detector_correction WHERE id = 1",
                [],
                |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?, r.get(3)?, r.get(4)?)),
            )
            .optional()
            .map_err(|e| self.err(e))?;
        let Some((w, h, scalars, summary, maps)) = row else {
            return Ok(None);
        };
        let bad = |what: &str, e: &dyn std::fmt::Display| {
            self.err(format!("detector_correction.{what}: {e}"))
        };
        let scalars = serde_json::from_str(&scalars).map_err(|e| bad("scalars", &e))?;
        let summary = serde_json::from_str(&summary).map_err(|e| bad("summary", &e))?;
        FrameCorrection::from_parts(w, h, &maps, scalars, summary)
            .map(Some)
            .map_err(|e| bad("maps", &e))
    }

    /// Records the start of a run; returns its id.
    ///
    /// # Errors
    /// SQLite errors.
    pub fn begin_run(&mut self, ids: [&str; 3]) -> Result<i64, StoreError> {
        self.conn
            .execute(
                "INSERT INTO run (started_utc, software, stage_alpha_id, stage_beta_id, camera_id) \
                 VALUES (?1, ?2, ?3, ?4, ?5)",
                params![utc_now(), software(), ids[0], ids[1], ids[2]],
            )
            .map_err(|e| self.err(e))?;
        Ok(self.conn.last_insert_rowid())
    }

    /// Records how a run ended.
    ///
    /// # Errors
    /// SQLite errors.
    pub fn end_run(&mut self, run: i64, outcome: &str) -> Result<(), StoreError> {
        self.conn
            .execute(
                "UPDATE run SET finished_utc = ?1, outcome = ?2 WHERE id = ?3",
                params![utc_now(), outcome, run],
            )
            .map_err(|e| self.err(e))?;
        Ok(())
    }

    /// Every run of the campaign, oldest first, with the hardware each run identified.
    ///
    /// # Errors
    /// SQLite errors.
    pub fn runs(&self) -> Result<Vec<RunRow>, StoreError> {
        let mut q = self
            .conn
            .prepare(
                "SELECT id, started_utc, finished_utc, outcome, stage_alpha_id, stage_beta_id, \
                 camera_id FROM run ORDER BY id",
            )
            .map_err(|e| self.err(e))?;
        let rows = q
            .query_map([], |r| {
                Ok(RunRow {
                    id: r.get(0)?,
                    started_utc: r.get(1)?,
                    finished_utc: r.get(2)?,
                    outcome: r.get(3)?,
                    ids: [
                        r.get::<_, Option<String>>(4)?.unwrap_or_default(),
                        r.get::<_, Option<String>>(5)?.unwrap_or_default(),
                        r.get::<_, Option<String>>(6)?.unwrap_or_default(),
                    ],
                })
            })
            .map_err(|e| self.err(e))?;
        rows.collect::<Result<Vec<_>, _>>().map_err(|e| self.err(e))
    }

    /// Every pointing, in visiting order.
    ///
    /// # Errors
    /// SQLite errors or a corrupt row.
    pub fn pointings(&self) -> Result<Vec<PointingRow>, StoreError> {
        let mut q = self
            .conn
            .prepare(
                "SELECT id, set_name, set_index, alpha_cmd_deg, beta_cmd_deg, acquisitions, \
                 status, reason, attempts, alpha_rb_deg, beta_rb_deg, exposure_s, temperature_c, \
                 window_x0, window_y0, window_width, window_height FROM pointing ORDER BY id",
            )
            .map_err(|e| self.err(e))?;
        let rows = q
            .query_map([], |r| {
                let status: String = r.get(6)?;
                let rb: (Option<f64>, Option<f64>) = (r.get(9)?, r.get(10)?);
                let w: [Option<u32>; 4] = [r.get(13)?, r.get(14)?, r.get(15)?, r.get(16)?];
                Ok((
                    PointingRow {
                        id: r.get(0)?,
                        pointing: Pointing {
                            set: r.get(1)?,
                            index: r.get(2)?,
                            alpha_deg: r.get(3)?,
                            beta_deg: r.get(4)?,
                            acquisitions: r.get(5)?,
                        },
                        status: Status::Pending,
                        reason: r.get(7)?,
                        attempts: r.get(8)?,
                        readback_deg: rb.0.zip(rb.1),
                        exposure_s: r.get(11)?,
                        temperature_c: r.get(12)?,
                        window: match w {
                            [Some(a), Some(b), Some(c), Some(d)] => Some([a, b, c, d]),
                            _ => None,
                        },
                    },
                    status,
                ))
            })
            .map_err(|e| self.err(e))?;
        let mut out = Vec::new();
        for row in rows {
            let (mut p, status) = row.map_err(|e| self.err(e))?;
            p.status = Status::parse(&status)
                .ok_or_else(|| self.err(format!("pointing {}: status {status:?}", p.id)))?;
            out.push(p);
        }
        Ok(out)
    }

    /// Counts per status and stored acquisitions.
    ///
    /// # Errors
    /// SQLite errors.
    pub fn progress(&self) -> Result<Progress, StoreError> {
        let c = |sql: &str| -> Result<u64, StoreError> {
            let n: i64 = self
                .conn
                .query_row(sql, [], |r| r.get(0))
                .map_err(|e| self.err(e))?;
            Ok(n.unsigned_abs())
        };
        Ok(Progress {
            total: c("SELECT COUNT(*) FROM pointing")?,
            done: c("SELECT COUNT(*) FROM pointing WHERE status = 'done'")?,
            failed: c("SELECT COUNT(*) FROM pointing WHERE status = 'failed'")?,
            acquisitions: c("SELECT COUNT(*) FROM acquisition")?,
        })
    }

    /// Stores a finished pointing and its acquisitions in one transaction.
    ///
    /// # Errors
    /// SQLite errors (then nothing of the pointing is stored).
    pub fn finish_pointing(
        &mut self,
        id: i64,
        run: i64,
        result: &PointingResult,
        acquisitions: &[Acquisition],
    ) -> Result<(), StoreError> {
        let path = self.path.clone();
        let e = |x: rusqlite::Error| s_err(&path, x);
        let tx = self.conn.transaction().map_err(e)?;
        {
            let mut ins = tx
                .prepare(
                    "INSERT INTO acquisition (pointing_id, n, time_unix_s, sequence, exposure_s, \
                     x0, y0, width, height, pixels, spots, frame_flags, spot_flags, x_px, y_px, \
                     sigma_x_px, sigma_y_px, flux_dn, peak_dn, snr, method, background_dn, \
                     background_sigma_dn) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, \
                     ?12, ?13, ?14, ?15, ?16, ?17, ?18, ?19, ?20, ?21, ?22, ?23)",
                )
                .map_err(e)?;
            let mut bytes = Vec::new();
            for a in acquisitions {
                bytes.clear();
                bytes.extend(a.pixels.iter().flat_map(|v| v.to_le_bytes()));
                let m = &a.measured;
                let s = m.spot;
                let g = |k: usize| s.map(|v| v[k]);
                ins.execute(params![
                    id,
                    a.n,
                    a.time_unix_s,
                    i64::try_from(a.sequence).unwrap_or(i64::MAX),
                    a.exposure_s,
                    a.window[0],
                    a.window[1],
                    a.window[2],
                    a.window[3],
                    bytes,
                    m.spots,
                    m.frame_flags,
                    m.spot_flags,
                    g(0),
                    g(1),
                    g(2),
                    g(3),
                    g(4),
                    g(5),
                    g(6),
                    m.method,
                    m.background.0,
                    m.background.1,
                ])
                .map_err(e)?;
            }
            tx.execute(
                "UPDATE pointing SET status = 'done', reason = NULL, attempts = ?2, run_id = ?3, \
                 alpha_rb_deg = ?4, beta_rb_deg = ?5, exposure_s = ?6, exposure_frames = ?7, \
                 temperature_c = ?8, window_x0 = ?9, window_y0 = ?10, window_width = ?11, \
                 window_height = ?12, finished_utc = ?13 WHERE id = ?1",
                params![
                    id,
                    result.attempts,
                    run,
                    result.readback_rad.0.to_degrees(),
                    result.readback_rad.1.to_degrees(),
                    result.exposure_s,
                    result.exposure_frames,
                    result.temperature_c,
                    result.window[0],
                    result.window[1],
                    result.window[2],
                    result.window[3],
                    utc_now(),
                ],
            )
            .map_err(e)?;
        }
        tx.commit().map_err(e)?;
        Ok(())
    }

    /// Records a pointing given up on.
    ///
    /// # Errors
    /// SQLite errors.
    pub fn fail_pointing(
        &mut self,
        id: i64,
        run: i64,
        attempts: u32,
        reason: &str,
    ) -> Result<(), StoreError> {
        self.conn
            .execute(
                "UPDATE pointing SET status = 'failed', reason = ?2, attempts = ?3, run_id = ?4, \
                 finished_utc = ?5 WHERE id = ?1",
                params![id, reason, attempts, run, utc_now()],
            )
            .map_err(|e| self.err(e))?;
        Ok(())
    }

    /// Sets failed pointings back to pending, so that the next run tries them again; returns
    /// how many.
    ///
    /// # Errors
    /// SQLite errors.
    pub fn reset_failed(&mut self) -> Result<usize, StoreError> {
        self.conn
            .execute(
                "UPDATE pointing SET status = 'pending', reason = NULL WHERE status = 'failed'",
                [],
            )
            .map_err(|e| self.err(e))
    }

    /// Visits every acquisition in (pointing, n) order with its pointing.
    ///
    /// # Errors
    /// SQLite errors, or the visitor's.
    pub fn for_each_acquisition(
        &self,
        mut f: impl FnMut(&PointingRow, &Acquisition) -> Result<(), StoreError>,
    ) -> Result<(), StoreError> {
        let pointings = self.pointings()?;
        let mut q = self
            .conn
            .prepare(
                "SELECT pointing_id, n, time_unix_s, sequence, exposure_s, x0, y0, width, height, \
                 pixels, spots, frame_flags, spot_flags, x_px, y_px, sigma_x_px, sigma_y_px, \
                 flux_dn, peak_dn, snr, method, background_dn, background_sigma_dn \
                 FROM acquisition ORDER BY pointing_id, n",
            )
            .map_err(|e| self.err(e))?;
        let mut rows = q.query([]).map_err(|e| self.err(e))?;
        while let Some(r) = rows.next().map_err(|e| self.err(e))? {
            let get = |r: &rusqlite::Row<'_>| -> rusqlite::Result<(i64, Acquisition)> {
                let blob: Vec<u8> = r.get(9)?;
                let x: Option<f64> = r.get(13)?;
                let spot = match x {
                    Some(x) => Some([
                        x,
                        r.get::<_, f64>(14)?,
                        r.get::<_, f64>(15)?,
                        r.get::<_, f64>(16)?,
                        r.get::<_, f64>(17)?,
                        r.get::<_, f64>(18)?,
                        r.get::<_, f64>(19)?,
                    ]),
                    None => None,
                };
                let method: Option<String> = r.get(20)?;
                Ok((
                    r.get(0)?,
                    Acquisition {
                        n: r.get(1)?,
                        time_unix_s: r.get(2)?,
                        sequence: r.get::<_, i64>(3)?.unsigned_abs(),
                        exposure_s: r.get(4)?,
                        window: [r.get(5)?, r.get(6)?, r.get(7)?, r.get(8)?],
                        pixels: blob
                            .chunks_exact(2)
                            .map(|b| u16::from_le_bytes([b[0], b[1]]))
                            .collect(),
                        measured: Measured {
                            spots: r.get(10)?,
                            frame_flags: r.get(11)?,
                            spot_flags: r.get(12)?,
                            spot,
                            method: method.as_deref().and_then(method_name),
                            background: (r.get(21)?, r.get(22)?),
                        },
                    },
                ))
            };
            let (pid, a) = get(r).map_err(|e| self.err(e))?;
            let p = usize::try_from(pid)
                .ok()
                .and_then(|i| pointings.get(i))
                .filter(|p| p.id == pid)
                .ok_or_else(|| self.err(format!("acquisition of unknown pointing {pid}")))?;
            f(p, &a)?;
        }
        Ok(())
    }
}

fn method_name(s: &str) -> Option<&'static str> {
    ["fit", "iwc", "com"].into_iter().find(|m| *m == s)
}

fn s_err(path: &Path, e: impl std::fmt::Display) -> StoreError {
    StoreError {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

/// `sunline <version>`.
pub fn software() -> String {
    format!("sunline {}", env!("CARGO_PKG_VERSION"))
}

/// Seconds since the Unix epoch, now.
pub fn unix_now() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

/// Now as ISO 8601 UTC, to the second.
pub fn utc_now() -> String {
    #[allow(clippy::cast_possible_truncation)]
    let s = unix_now().floor() as i64;
    utc(s)
}

/// Unix seconds as ISO 8601 UTC (`2026-12-13T17:06:50Z`), by the civil-from-days algorithm.
pub fn utc(unix_s: i64) -> String {
    let days = unix_s.div_euclid(86_400);
    let sec = unix_s.rem_euclid(86_400);
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}Z",
        sec / 3600,
        sec / 60 % 60,
        sec % 60
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn utc_of_known_instants() {
        assert_eq!(utc(0), "1970-01-01T00:00:00Z");
        assert_eq!(utc(951_782_400), "2000-02-29T00:00:00Z");
        assert_eq!(utc(1_797_181_610), "2026-12-13T17:06:50Z");
        assert_eq!(utc(-1), "1969-12-31T23:59:59Z");
    }
}
