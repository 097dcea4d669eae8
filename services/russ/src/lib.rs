//! The library behind the `russ` command: the supervisor and its status file.

/// Why a `russ` command failed: the typed error of whatever failed, with its causes, up to
/// `main`, which prints the chain.
pub type CliError = Box<dyn std::error::Error + Send + Sync>;

pub mod bench;
pub mod check_cmd;
pub mod dataset_cmd;
pub mod demo;
pub mod display_cmd;
pub mod eval;
pub mod experiment;
pub mod gaze_cmd;
pub mod record;
pub mod replay;
pub mod report;
pub mod robot_cmd;
pub mod scan;
pub mod sim_cmd;
pub mod status;
pub mod supervisor;
