use clap::Parser;

fn main() -> std::process::ExitCode {
    let cli = match trainer::cli::Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) if !e.use_stderr() => {
            // --help and --version
            let _ = e.print();
            return std::process::ExitCode::SUCCESS;
        }
        Err(e) => {
            // One clear line, not a page of usage (but keep the list of valid values).
            let text = e.to_string();
            let first = text.lines().next().unwrap_or("error: invalid arguments");
            match text
                .lines()
                .map(str::trim)
                .find(|l| l.starts_with("[possible values"))
            {
                Some(values) => eprintln!("{first} {values}"),
                None => eprintln!("{first}"),
            }
            return std::process::ExitCode::from(2);
        }
    };
    // Log events to stderr; `RUST_LOG=debug` (or `warn`, …) changes the level.
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn"));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_target(false)
        .init();
    match trainer::cli::run(cli) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
