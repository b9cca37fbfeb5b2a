//! The viswarp-server test harness (one binary): exact-answer engine tests and the
//! in-process `serve` lifecycle.
mod bvh;
mod control;
mod exact;
mod export;
mod features;
mod import;
mod malformed;
mod mocap;
mod retarget;
mod roles;
mod scenarios;
mod serve;
mod step;
mod units;
