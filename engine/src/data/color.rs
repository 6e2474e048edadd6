//! sRGB transfer functions (IEC 61966-2-1). Light adds linearly in radiance, so the physics runs
//! on linear values; camera frames are sRGB-encoded.

/// Encoded sRGB value in [0, 1] to linear radiance.
pub fn srgb_to_linear(c: f64) -> f64 {
    if c <= 0.04045 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

/// Linear radiance to encoded sRGB, clamped to [0, 1].
pub fn linear_to_srgb(l: f64) -> f64 {
    let l = l.clamp(0.0, 1.0);
    if l <= 0.003_130_8 {
        l * 12.92
    } else {
        1.055 * l.powf(1.0 / 2.4) - 0.055
    }
}

/// Which values a fit composites: the physically right default, or the encoded values that most
/// NeRF code and synthetic-haze benchmarks use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ColorSpace {
    /// Decode sRGB on input, composite in linear radiance, encode on output.
    #[default]
    Linear,
    /// Composite the encoded (display) values directly.
    Display,
}

impl ColorSpace {
    /// An input-encoded (sRGB) value as this space composites it.
    pub fn decode(self, v: f64) -> f64 {
        match self {
            ColorSpace::Linear => srgb_to_linear(v),
            ColorSpace::Display => v,
        }
    }

    /// A composited value back in the input encoding, clamped to [0, 1].
    pub fn encode(self, v: f64) -> f64 {
        match self {
            ColorSpace::Linear => linear_to_srgb(v),
            ColorSpace::Display => v.clamp(0.0, 1.0),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_known_values() {
        assert!((srgb_to_linear(0.5) - 0.214_041_14).abs() < 1e-7);
        assert_eq!(srgb_to_linear(0.0), 0.0);
        assert!((srgb_to_linear(1.0) - 1.0).abs() < 1e-12);
        for i in 0..=255 {
            let c = f64::from(i) / 255.0;
            assert!((linear_to_srgb(srgb_to_linear(c)) - c).abs() < 1e-9, "{c}");
        }
        assert_eq!(linear_to_srgb(-1.0), 0.0);
        assert!((linear_to_srgb(2.0) - 1.0).abs() < 1e-12);
    }
}
