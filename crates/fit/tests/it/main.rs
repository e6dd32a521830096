//! Integration tests of sunline-fit: the solver, model (3), the networks, calibration files.

mod calibrate;
mod codegen;
