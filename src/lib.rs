//! probelight: Bayesian Relighting (Fuchs, Blanz, Seidel 2005) for a small capture box.
//!
//! The method is in `docs/method.md`, the layout in `ARCHITECTURE.md`. Module map: [`solver`] (the maths, no I/O),
//! [`probe`] (probe images and synthetic probes), [`image_io`] (reading and writing images),
//! [`session`] (the on-disk session store), [`pipeline`] (import, train, relight, eval over a
//! session), [`synth`] (the physically based renderer).

// Index loops mirror the maths (A_ij, V_jk) and are clearer than iterator chains there.
#![allow(clippy::needless_range_loop)]

pub mod appliance;
pub mod base;
pub mod bench;
pub mod board;
pub mod camera;
pub mod console;
pub mod demo;
pub mod figure;
pub mod hw;
pub mod image_io;
pub mod pipeline;
pub mod probe;
pub mod rng;
pub mod sensor;
pub mod session;
pub mod solver;
pub mod synth;
pub mod web;
