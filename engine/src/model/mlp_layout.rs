//! The shape of an MLP and where its parameters and activations live. Mirrors
//! `spirv/kernels/mlp_layout.glsl` exactly; the GPU tests would fail on any drift.
//!
//! Widths are padded to multiples of 4 (kernels move `vec4`s); padding weights are zero and
//! receive zero gradients, so they stay zero. Each layer's weights start at a 64-float
//! (256-byte) boundary so that any layer can be bound as a uniform buffer on any device.

use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};

/// Allowed hidden widths (they shape shared memory and unrolled loops).
pub const WIDTHS: [u32; 4] = [16, 32, 64, 128];
/// Allowed numbers of hidden layers.
pub const HIDDEN_LAYERS: std::ops::RangeInclusive<u32> = 1..=4;
/// Largest input or output width.
pub const MAX_IO: u32 = 128;

/// Output activation. Codes match `common.glsl`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Activation {
    /// Identity.
    None = 0,
    /// max(z, 0).
    Relu = 1,
    /// 1 / (1 + e^-z).
    Sigmoid = 2,
    /// e^z.
    Exp = 3,
    /// log(1 + e^z).
    Softplus = 4,
}

/// The shape of one MLP: `n_in -> width (x hidden, ReLU) -> n_out (output activation)`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MlpShape {
    /// Input features (1..=128).
    pub n_in: u32,
    /// Hidden width, one of 16, 32, 64, 128.
    pub width: u32,
    /// Hidden layers (1..=4); the network has `hidden + 1` weight matrices.
    pub hidden: u32,
    /// Outputs (1..=128).
    pub n_out: u32,
    /// Activation of the output layer.
    pub output: Activation,
}

/// Where one layer's parameters live (offsets in floats from the network's base).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LayerLayout {
    /// Padded input width (multiple of 4).
    pub n_in: u32,
    /// Padded output width (multiple of 4).
    pub n_out: u32,
    /// Activation applied to this layer's output.
    pub act: Activation,
    /// First weight W\[0\]\[0\] (row-major `W[out][in]`), 64-float aligned.
    pub weight_offset: u32,
    /// First bias, directly after the weights.
    pub bias_offset: u32,
}

impl LayerLayout {
    /// Weights plus biases.
    pub fn param_count(&self) -> u32 {
        self.n_out * self.n_in + self.n_out
    }
}

/// The full layout of one MLP.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MlpLayout {
    /// The shape it was computed from.
    pub shape: MlpShape,
    /// Layers 0..=hidden.
    pub layers: Vec<LayerLayout>,
    /// Floats the network occupies in the flat parameter buffer (64-aligned).
    pub param_floats: u32,
}

fn pad4(n: u32) -> u32 {
    n.div_ceil(4) * 4
}

fn align64(n: u32) -> u32 {
    n.div_ceil(64) * 64
}

impl MlpShape {
    /// Checks the shape against the allowed sizes; the message names the allowed values.
    pub fn validate(&self) -> Result<()> {
        if !WIDTHS.contains(&self.width) {
            return Err(Error::Config(format!("MLP width {} not allowed; allowed: {WIDTHS:?}", self.width)));
        }
        if !HIDDEN_LAYERS.contains(&self.hidden) {
            return Err(Error::Config(format!("MLP hidden layers {} not allowed; allowed: 1..=4", self.hidden)));
        }
        for (what, n) in [("n_in", self.n_in), ("n_out", self.n_out)] {
            if n == 0 || n > MAX_IO {
                return Err(Error::Config(format!("MLP {what} = {n} not allowed; allowed: 1..={MAX_IO}")));
            }
        }
        Ok(())
    }

    /// Padded input width.
    pub fn in_padded(&self) -> u32 {
        pad4(self.n_in)
    }

    /// Padded output width.
    pub fn out_padded(&self) -> u32 {
        pad4(self.n_out)
    }

    /// Multiply-adds per row of one forward pass (padded sizes, as the kernels execute them).
    pub fn macs_per_row(&self) -> u64 {
        self.layout().map(|l| l.layers.iter().map(|l| u64::from(l.n_in * l.n_out)).sum()).unwrap_or(0)
    }

    /// The parameter layout, relative to a base offset of 0.
    pub fn layout(&self) -> Result<MlpLayout> {
        self.validate()?;
        let mut layers = Vec::with_capacity(self.hidden as usize + 1);
        let mut off = 0u32;
        for l in 0..=self.hidden {
            let n_in = if l == 0 { self.in_padded() } else { self.width };
            let last = l == self.hidden;
            let n_out = if last { self.out_padded() } else { self.width };
            let act = if last { self.output } else { Activation::Relu };
            let layer = LayerLayout { n_in, n_out, act, weight_offset: off, bias_offset: off + n_in * n_out };
            off = align64(off + layer.param_count());
            layers.push(layer);
        }
        Ok(MlpLayout { shape: *self, layers, param_floats: off })
    }
}

impl MlpLayout {
    /// Float offset of activation block `l` (rows of layer l's output) for `capacity` rows.
    /// Hidden blocks are `capacity * width` floats; the output block, last, is
    /// `capacity * out_padded` (mirrors `act_block_offset`).
    pub fn act_block_offset(&self, capacity: u32, l: usize) -> u64 {
        l as u64 * u64::from(capacity) * u64::from(self.shape.width)
    }

    /// Floats of the activation (and activation-gradient) buffer for `capacity` rows.
    pub fn act_floats(&self, capacity: u32) -> u64 {
        self.act_block_offset(capacity, self.layers.len() - 1)
            + u64::from(capacity) * u64::from(self.shape.out_padded())
    }

    /// Parameter indices that are padding (always zero).
    pub fn is_padding(&self, index: u32) -> bool {
        for (li, l) in self.layers.iter().enumerate() {
            let real_in = if li == 0 { self.shape.n_in } else { l.n_in };
            let real_out = if li == self.layers.len() - 1 { self.shape.n_out } else { l.n_out };
            if index >= l.weight_offset && index < l.bias_offset {
                let k = index - l.weight_offset;
                return k / l.n_in >= real_out || k % l.n_in >= real_in;
            }
            if index >= l.bias_offset && index < l.bias_offset + l.n_out {
                return index - l.bias_offset >= real_out;
            }
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layout_offsets_by_hand() {
        let s = MlpShape { n_in: 3, width: 16, hidden: 2, n_out: 1, output: Activation::Sigmoid };
        let l = s.layout().unwrap();
        // layer 0: 16 x 4 weights + 16 biases = 80 floats -> next at 128
        assert_eq!((l.layers[0].n_in, l.layers[0].n_out, l.layers[0].bias_offset), (4, 16, 64));
        assert_eq!(l.layers[1].weight_offset, 128);
        // layer 1: 16 x 16 + 16 = 272 -> 128 + 272 = 400 -> 448
        assert_eq!(l.layers[2].weight_offset, 448);
        // layer 2: 4 x 16 + 4 = 68 -> 516 -> 576
        assert_eq!(l.param_floats, 576);
        assert_eq!(l.layers[2].act, Activation::Sigmoid);
        assert_eq!(l.layers[1].act, Activation::Relu);
        assert!(l.is_padding(3) && !l.is_padding(2)); // input column 3 of row 0 is padding
        assert!(l.is_padding(448 + 16) && !l.is_padding(448 + 15)); // output row 1 of the last layer
        assert!(l.is_padding(448 + 64 + 1) && !l.is_padding(448 + 64));
    }

    #[test]
    fn rejects_shapes_outside_the_allowed_set_and_names_them() {
        let ok = MlpShape { n_in: 32, width: 64, hidden: 2, n_out: 16, output: Activation::None };
        ok.validate().unwrap();
        let e = MlpShape { width: 48, ..ok }.validate().unwrap_err().to_string();
        assert!(e.contains("48") && e.contains("[16, 32, 64, 128]"), "{e}");
        assert!(MlpShape { hidden: 5, ..ok }.validate().is_err());
        assert!(MlpShape { hidden: 0, ..ok }.validate().is_err());
        assert!(MlpShape { n_in: 0, ..ok }.validate().is_err());
        assert!(MlpShape { n_out: 129, ..ok }.validate().is_err());
    }

    #[test]
    fn every_layer_is_uniform_bindable() {
        for &width in &WIDTHS {
            let s = MlpShape { n_in: 128, width, hidden: 4, n_out: 128, output: Activation::None };
            for l in s.layout().unwrap().layers {
                assert_eq!(l.weight_offset % 64, 0);
                assert!(l.n_in * l.n_out * 4 <= 65536, "a layer's weights must fit the 64 KiB UBO minimum max");
            }
        }
    }
}
