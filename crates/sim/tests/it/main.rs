//! The twin as a campaign sees it: through the hal traits, against models (1) and (2).
#![allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]

mod table4;
mod twin;
