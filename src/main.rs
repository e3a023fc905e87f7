//! The `cssc` command line (SPEC.md). Each command exits 0 on success and non-zero with a
//! one-line cause on bad input.

mod cli;

fn main() {
    let r = cli::run();
    if cssc::gpu::launch::profiling() {
        eprint!("{}", cssc::gpu::launch::profile_table());
    }
    if let Err(e) = r {
        // after a GPU fault (out of memory, device loss) other errors are its consequences
        let msg = cssc::gpu::GpuContext::shared_fault()
            .unwrap_or_else(|| format!("{e:#}"))
            .replace('\n', " ");
        eprintln!("error: {msg}");
        std::process::exit(1);
    }
}
