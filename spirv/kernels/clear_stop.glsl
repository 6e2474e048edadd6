// Where a ray's clear scene is done: behind clear transmittance CLEAR_STOP_T (instant-ngp's
// threshold) render_skip evaluates nothing more and render_loss gives the networks no gradient
// (reference::render::FIELD_GRAD_STOP_T; CLEAR_STOP_TAU = -ln of it,
// reference::skipping::STOP_TAU).
const float CLEAR_STOP_T = 1e-4;
const float CLEAR_STOP_TAU = 9.2103404;
