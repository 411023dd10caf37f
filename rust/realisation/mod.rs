//! From the impulse response to a coefficient set a rational model can be built on (docs/method.md
//! section 6): the complete orthogonal decomposition ([`cod`]) and the least-L1 coefficients by
//! a clarabel LP ([`l1`]). Pade and balanced reduction are in the Python layer.

pub mod cod;
pub mod l1;
