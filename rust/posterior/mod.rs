//! What follows from a fit (docs/method.md sections 4 and 11): the responses of the posterior
//! mean ([`response`], exact eq. 19), the model handle that owns kernel, support, coefficients and
//! noise terms ([`identified`]), and the posterior covariances of every response ([`bands`]).

pub mod bands;
pub mod identified;
pub mod response;
