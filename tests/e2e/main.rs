//! End-to-end tests: real `raftsweep-server` and `raftsweep-worker` processes, a real
//! SQLite file in a temporary directory, real HTTP on 127.0.0.1.

mod auth;
mod calibration;
mod calibration_ui;
mod chaos;
mod cli;
mod contrasts;
mod dashboard;
mod deploy;
mod faults;
mod fencing;
mod helpers;
mod limits;
mod resume;
mod slurm;
mod snapshots;
mod submit;
mod sweep;
mod validation;
