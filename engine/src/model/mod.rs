//! Network shapes and parameter layouts: pure CPU data, unit-tested without a device.

pub mod field_layout;
pub mod medium;
pub mod mlp_layout;

pub use field_layout::{FieldConfig, FieldLayout, HashGridConfig};
pub use medium::MediumKind;
pub use mlp_layout::{Activation, LayerLayout, MlpLayout, MlpShape};
