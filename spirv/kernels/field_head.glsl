// Density parameterisation shared by field_head and field_head_backward, mirrored by
// reference::field::{DENSITY_SHIFT, DENSITY_EXP_MAX}: sigma_c = exp(min(raw + SHIFT, EXP_MAX)).
// A fresh network (raw ~ 0) starts with sigma_c = 0.018 per unit. (-8, nearly transparent,
// was tried: the fit then built surfaces slower and the fog absorbed them, sigma_p +25%.)
const float DENSITY_SHIFT = -4.0;
const float DENSITY_EXP_MAX = 15.0;
