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
