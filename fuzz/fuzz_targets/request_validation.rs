//! Request validation: any bytes decoded as a WarpStepRequest (config and frame) or an
//! EstimateFeaturesRequest are parsed against the built-in scenes, never panicking.
#![no_main]
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    viswarp_server::service::fuzz::validate(data);
});
