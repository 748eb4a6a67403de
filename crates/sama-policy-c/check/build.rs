//! Compiles `check.c` against the header, warnings as errors, into the static library the
//! tests call.

fn main() {
    println!("cargo:rerun-if-changed=check.c");
    println!("cargo:rerun-if-changed=../include/sama_policy.h");
    cc::Build::new()
        .file("check.c")
        .include("../include")
        .flag_if_supported("-std=c11")
        .flag_if_supported("-pedantic")
        .warnings(true)
        .extra_warnings(true)
        .warnings_into_errors(true)
        .compile("sama_c_check");
}
