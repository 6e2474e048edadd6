//! Scenes: images and colour encoding, cameras and rays, the transforms.json loader, and the
//! built-in synthetic foggy street generator.

pub mod color;
pub mod image;
#[cfg(feature = "io")]
pub mod image_io;
