//! The font of every text drawn into a PNG (figures, GIF frames, annotated camera frames): an
//! embedded copy of DejaVu Sans (`assets/DejaVuSans.ttf`, licence in
//! `assets/DejaVuSans-LICENSE.txt`) registered once per process with plotters, so no system
//! fonts are needed.

use plotters::style::{register_font, FontStyle};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Once;

/// The embedded TTF (DejaVu Sans 2.37, Bitstream Vera licence).
const FONT_BYTES: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");
/// The plotters family name the font is registered under.
pub(crate) const FONT_FAMILY: &str = "sans-serif";

/// Registers the embedded font with plotters exactly once per process; whether it succeeded.
///
/// `Once` makes concurrent first calls wait for the one registration; the outcome is published
/// through an atomic so every later call is a load.
pub(crate) fn ensure_font() -> bool {
    static INIT: Once = Once::new();
    static OK: AtomicBool = AtomicBool::new(false);
    INIT.call_once(|| {
        let ok = register_font(FONT_FAMILY, FontStyle::Normal, FONT_BYTES).is_ok();
        OK.store(ok, Ordering::Release);
    });
    OK.load(Ordering::Acquire)
}
