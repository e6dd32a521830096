//! A store's measurements for calibration: per pointing the read-back angles and the usable
//! acquisitions' centroids.

use sunline_core::{Flags, PixelGrid};
use sunline_fit::{CampaignId, Measurements, Pointing};

use crate::store::{Status, Store, StoreError};

/// Flags that make an acquisition unusable for calibration: a centroid that is not a whole,
/// single, measured spot, whose every pixel was read. (`fit_fallback`, `hot_pixel`,
/// `hot_pixels_rejected` are fine: the value is still a sound centroid.)
pub fn usable(spots: u32, frame: u32, spot: u32) -> bool {
    let bad_frame = Flags::NO_SPOT.bits()
        | Flags::MULTIPLE_SPOTS.bits()
        | Flags::BACKGROUND_UNRELIABLE.bits()
        | Flags::TRUNCATED.bits();
    let bad_spot = Flags::SATURATED.bits()
        | Flags::WINDOW_EDGE.bits()
        | Flags::FRAME_EDGE.bits()
        | Flags::LOW_SNR.bits()
        | Flags::NOT_CONVERGED.bits()
        | Flags::TRUNCATED.bits()
        | Flags::NON_FINITE.bits()
        | Flags::BLENDED.bits();
    spots == 1 && frame & bad_frame == 0 && spot & bad_spot == 0
}

/// The measurements of every `done` pointing of `store`.
///
/// # Errors
/// The store's errors; a store without its pixel pitch or frame size.
pub fn measurements(store: &Store) -> Result<Measurements, StoreError> {
    let err = |m: String| StoreError {
        path: store.path().to_path_buf(),
        message: m,
    };
    let pitch_um: f64 = store
        .meta("pixel_pitch_um")?
        .and_then(|v| v.parse().ok())
        .ok_or_else(|| err("meta pixel_pitch_um: expected the pixel pitch, µm".into()))?;
    let frame = store.meta("frame_size")?.unwrap_or_default();
    let (w, h) = frame
        .split_once('x')
        .and_then(|(a, b)| Some((a.parse::<u32>().ok()?, b.parse::<u32>().ok()?)))
        .ok_or_else(|| {
            err(format!(
                "meta frame_size: expected WxH (written by the first run), found {frame:?}"
            ))
        })?;
    let rows = store.pointings()?;
    let mut pointings: Vec<Pointing> = Vec::new();
    let mut index = vec![usize::MAX; rows.len()];
    for (i, r) in rows.iter().enumerate() {
        if r.status != Status::Done {
            continue;
        }
        let Some((a, b)) = r.readback_deg else {
            continue;
        };
        index[i] = pointings.len();
        pointings.push(Pointing {
            set: r.pointing.set.clone(),
            index: r.pointing.index,
            alpha: a.to_radians(),
            beta: b.to_radians(),
            commanded_deg: [r.pointing.alpha_deg, r.pointing.beta_deg],
            centroids: Vec::with_capacity(r.pointing.acquisitions as usize),
            rejected: 0,
        });
    }
    store.for_each_acquisition(|p, a| {
        let k = usize::try_from(p.id)
            .ok()
            .and_then(|i| index.get(i).copied())
            .unwrap_or(usize::MAX);
        if let Some(pt) = pointings.get_mut(k) {
            let m = &a.measured;
            match m.spot {
                Some(s) if usable(m.spots, m.frame_flags, m.spot_flags) => {
                    pt.centroids.push([s[0], s[1]]);
                }
                _ => pt.rejected += 1,
            }
        }
        Ok(())
    })?;
    Ok(Measurements {
        grid: PixelGrid::centred(w, h, pitch_um * 1e-6),
        pointings,
        campaign: CampaignId {
            name: store
                .meta("plan_json")?
                .and_then(|j| serde_json::from_str::<crate::Plan>(&j).ok())
                .map(|p| p.name)
                .unwrap_or_default(),
            store: store.path().display().to_string(),
            created_utc: store.meta("created_utc")?.unwrap_or_default(),
            seed: store.meta("seed")?.unwrap_or_default(),
        },
    })
}
