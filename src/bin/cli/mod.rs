//! What the command-line tools share.

/// Writes `out` to standard output.
pub fn emit(out: &str) -> anyhow::Result<()> {
    use std::io::Write;
    Ok(stdout().write_all(out.as_bytes())?)
}

/// Standard output, whose closed pipe (`| head`) is an error of its own
/// ([`StdoutClosed`]), told apart from a closed pipe an output file was.
pub fn stdout() -> impl std::io::Write {
    Stdout(std::io::stdout().lock())
}

/// The reader of standard output has gone.
#[derive(Debug, thiserror::Error)]
#[error("standard output was closed")]
pub struct StdoutClosed;

struct Stdout(std::io::StdoutLock<'static>);

impl Stdout {
    fn mark(e: std::io::Error) -> std::io::Error {
        if e.kind() == std::io::ErrorKind::BrokenPipe {
            std::io::Error::new(std::io::ErrorKind::BrokenPipe, StdoutClosed)
        } else {
            e
        }
    }
}

impl std::io::Write for Stdout {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.0.write(buf).map_err(Self::mark)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.0.flush().map_err(Self::mark)
    }
}

/// Whether `e` comes from writing to standard output after its reader went
/// (`| head`): the tools then stop quietly, as if it had been read. A closed
/// pipe that an output file (`-o`) was is an error like any other.
pub fn is_broken_pipe(e: &anyhow::Error) -> bool {
    e.chain().any(|c| {
        c.downcast_ref::<std::io::Error>()
            .and_then(|io| io.get_ref())
            .is_some_and(|inner| inner.is::<StdoutClosed>())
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

/// Exits (status 2, as for any usage error) where the first argument is
/// neither an option, one of `subcommands`, a name with an extension nor a
/// path where anything is found: a mistyped subcommand, which clap would otherwise
/// report as a positional argument clashing with a subcommand, or the tool
/// as a file of an unsupported format.
pub fn refuse_unknown_first_word(tool: &str, subcommands: &[&str]) {
    let Some(first) = std::env::args_os().nth(1) else {
        return;
    };
    let path = std::path::Path::new(&first);
    let word = first.to_string_lossy();
    // Anything there (a dangling link, a path this user may not read) is
    // left to the error of opening it.
    let absent = matches!(std::fs::symlink_metadata(path), Err(e) if e.kind() == std::io::ErrorKind::NotFound);
    if word.starts_with('-')
        || subcommands.contains(&&*word)
        || word == "help"
        || path.extension().is_some()
        || !absent
    {
        return;
    }
    eprintln!(
        "{tool}: error: `{word}` is neither a subcommand ({}) nor a file; see `{tool} --help`",
        subcommands.join(", ")
    );
    std::process::exit(2);
}
