//! The `cssc` command line (SPEC.md). Each command exits 0 on success and non-zero with a
//! one-line cause on bad input.

mod cli;

fn main() {
    let r = cli::run();
    if cssc::gpu::launch::profiling() {
        eprint!("{}", cssc::gpu::launch::profile_table());
    }
    if let Err(e) = r {
        eprintln!("error: {}", cssc::gpu::fault::error_line(&e));
        std::process::exit(1);
    }
}
