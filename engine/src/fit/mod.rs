//! Fitting a scene: initialisation from data (METHOD.md 2b), the loop (many steps per
//! submit, losses read back once per submit, step/time budget, cancellation, progress
//! events), and what a fit reports.

pub mod composite;
pub mod config;
pub mod gpu_scene;

pub use config::{FitConfig, LrSchedule};
pub use gpu_scene::{GpuScene, Normalization, StepReport};
pub mod run;

pub use run::{choose_medium, fit, fog_estimate, Control, FitOutcome, Fitted, FogEstimate, Progress};
pub mod saved;
pub mod session;

pub use gpu_scene::Snapshot;
pub use saved::{SavedCamera, SavedHeader, SavedScene};
pub use session::{fitted_downscale, BudgetPolicy, Medium, Pixel, Session, Target, MAX_FITTED_PIXELS};
