//! no_std canary: links sunline-core without std (see Cargo.toml).
#![no_std]

use core::panic::PanicInfo;

#[panic_handler]
fn panic(_: &PanicInfo<'_>) -> ! {
    loop {}
}

/// Touches the core's float maths, image views and models so that they are linked.
#[unsafe(no_mangle)]
pub extern "C" fn sunline_canary(x: f64) -> f64 {
    let s = sunline_core::SunAngles::new(x, 0.2).to_sun_vector();
    let px = [0u16; 16];
    let w = sunline_core::ImageView::new(&px, 4, 4).map_or(0, |v| v.width());
    s.to_angles().alpha + w as f64
}

/// Uses the hal's types, so that the hal is linked too.
#[unsafe(no_mangle)]
pub extern "C" fn sunline_canary_hal(w: u32) -> usize {
    let win = sunline_hal::Window {
        x0: 0,
        y0: 0,
        width: w,
        height: w,
    };
    let kind = sunline_hal::ErrorKind::Timeout;
    win.len() + usize::from(kind == sunline_hal::ErrorKind::Other)
}

/// A calibration compiled in as constants (`sunline codegen`), evaluated without std or alloc.
mod generated {
    include!("../../../testdata/cal-nn3.rs");
}

/// Measures a spot with the generated calibration, so that the flight path is linked.
#[unsafe(no_mangle)]
pub extern "C" fn sunline_canary_calibration(x_px: f64, y_px: f64) -> f64 {
    let m = generated::CALIBRATION.measure(x_px, y_px);
    m.angles.alpha + m.angles.beta + f64::from(m.flags.bits())
}
