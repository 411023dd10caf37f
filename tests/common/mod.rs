// Each test crate uses a part of these helpers: the rest is not dead code.
#![allow(dead_code)]

pub mod white_reference;
