//! What the command-line tools share.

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
