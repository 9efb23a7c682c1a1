//! What the command-line tools share.

/// Writes `out` to standard output.
pub fn emit(out: &str) -> anyhow::Result<()> {
    use std::io::Write;
    Ok(std::io::stdout().lock().write_all(out.as_bytes())?)
}

/// Whether `e` comes from writing to a pipe whose reader has gone (`| head`):
/// the tools then stop quietly, as if the output had been read.
pub fn is_broken_pipe(e: &anyhow::Error) -> bool {
    e.chain().any(|c| {
        c.downcast_ref::<std::io::Error>()
            .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
    })
}

/// A spinner with the elapsed time and a message, or nothing with `quiet`.
pub fn spinner(quiet: bool) -> indicatif::ProgressBar {
    if quiet {
        return indicatif::ProgressBar::hidden();
    }
    let b = indicatif::ProgressBar::new_spinner();
    b.set_style(
        indicatif::ProgressStyle::with_template("{spinner} {elapsed:>4} {msg}")
            .expect("valid template"),
    );
    b.enable_steady_tick(std::time::Duration::from_millis(100));
    b
}

/// Makes SIGINT, SIGTERM and SIGHUP remove the temporary files the process holds
/// (`linespace::output`) before it exits with status 130, so an interrupted
/// run leaves no more behind than a failed one.
pub fn clean_up_on_interrupt() {
    // Fails only where a handler is set already.
    let _ = ctrlc::set_handler(|| {
        linespace::output::remove_pending();
        std::process::exit(130);
    });
}
