//! Scenes: images and colour encoding, cameras and rays, the transforms.json loader, and the
//! built-in synthetic foggy street generator.

pub mod camera;
pub mod color;
pub mod files;
pub mod image;
#[cfg(feature = "io")]
pub mod image_io;
pub mod scene;
pub mod synthetic;
#[cfg(feature = "io")]
pub mod transforms;

pub use scene::{FogTruth, Frame, Scene, Split};
