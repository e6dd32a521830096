//! # sunline-campaign: plans, the runner, the store, exports
//!
//! The paper's control terminal (§2.4) as a library. A campaign is
//!
//! 1. a **plan** ([`Plan`]), TOML, validated in full before anything moves: point sets (grids,
//!    the single-axis lines along them, explicit lists), acquisitions per pointing, the
//!    shutter policy (fixed, or the facility's rule: the spot-centre pixel at 80 % of the
//!    linear limit), windowed or full-frame readout, settling, velocity, retries;
//! 2. a **runner** ([`Runner`]) generic over `sunline-hal`'s `RotationStage` and `Camera`:
//!    it cannot tell the digital twin from a laboratory;
//! 3. a **store** ([`Store`]): one SQLite file per campaign, one transaction per pointing,
//!    resumable after a crash or Ctrl-C with the same frames on the twin;
//! 4. **exports**: CSV (a row per acquisition) and FITS windows.
//!
//! The campaign's pointings are numbered in visiting order: the zenith reference (if the plan
//! has one) is pointing 0, then the sets in the order the plan lists them.
//!
//! ## What a pointing does
//! Move both stages; wait on target (timeout from the plan); settle; read both stages back
//! (the store's truth, as the paper's); read the detector temperature; take a full frame at
//! the last pointing's exposure and find the spot in it (a brighter or dimmer frame if there
//! is none, or it is saturated); cut the window around it (its corner is stored with every
//! acquisition); with the automatic policy scale the exposure on windowed frames until the
//! spot-centre pixel's output is within the tolerance of the target; acquire the N frames;
//! centroid each with `sunline-core` (the flags are stored: a flagged frame is kept, never
//! silently dropped); commit.
//!
//! ## Detector correction
//! A plan with `[detector] correction = "measure"` has the detector calibrated first, as a
//! laboratory does before it calibrates a sensor: dark frames at two exposures and flat
//! fields ([`correction`]), kept in the store; every acquisition is then centroided on its
//! dark- and flat-corrected frame (the exposure rule still reads raw frames, and the raw
//! pixels are what is stored). A resumed campaign reads the correction back from the store.
//! On the twin the frames come from its detector with the sun shuttered and under a uniform
//! source; a replay camera has neither, and such a plan is refused for it.
//!
//! ## Faults
//! A device error is handled by its kind's [`sunline_hal::Action`]: a timeout, a protocol
//! error or a dropped link is retried (`motion.retries` extra attempts, from the move on); an
//! unreferenced stage is referenced first; a target past a limit or a refused argument skips
//! the pointing, recorded as `failed` with the reason; anything else stops the run with the
//! pointing still pending, so that a resume takes it up. A measurement that cannot be made
//! (no spot in the full frame, several spots where a window needs one) fails the pointing.
//! `motion.on_failure = "abort"` stops the campaign at the first failed pointing instead.
//!
//! ## Reproducibility
//! The store records the plan as written and as validated, the sensor's configuration, the
//! seed, the software version and, per run, the devices' identification. A resume refuses a
//! store made by another plan or seed. On the twin every frame is a function of the seed,
//! the commanded angles and the frame's number since the move, so a resumed campaign stores
//! the same pixels as an uninterrupted one (the test kills the process 20 times to check).
#![warn(missing_docs)]

pub mod correction;
pub mod export;
pub mod measurements;
pub mod plan;
pub mod runner;
pub mod store;

pub use correction::{CorrectionError, CorrectionSummary, FrameCorrection, Light, MeanFrame};
pub use export::{CSV_COLUMNS, write_csv, write_fits_dir};
pub use measurements::{measurements, usable};
pub use plan::{
    CorrectionFiles, CorrectionPlan, ExposurePolicy, OnFailure, Order, PLAN_PRESETS, Plan,
    PlanError, PointSet, Pointing, Readout,
};
pub use runner::{Observer, Outcome, Pacing, Quiet, Rig, RunError, Runner, Setup, Summary};
pub use store::{
    Acquisition, Measured, PointingRow, Progress, Provenance, RunRow, SCHEMA_VERSION, Status,
    Store, StoreError,
};
