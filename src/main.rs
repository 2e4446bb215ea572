//! The `earshot` command line: parse → resolve (flags and config into checked settings,
//! exit 2 on a mistake, before anything is opened) → dispatch → one exit-code map.

use std::process::ExitCode;

use clap::Parser;
use earshot::cli::{resolve, Cli};
use earshot::config::ConfigError;

/// Usage and configuration mistakes exit 2; failures at run time exit 1.
fn exit_code(e: &anyhow::Error) -> u8 {
    let usage = e.downcast_ref::<ConfigError>().is_some()
        || matches!(
            e.downcast_ref::<earshot_base::BaseError>(),
            Some(
                earshot_base::BaseError::BadEndpoint { .. }
                    | earshot_base::BaseError::UnknownProfile { .. }
            )
        );
    if usage {
        2
    } else {
        1
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    // The DDS stack reports every unreachable peer at warning level, many a second: its
    // errors only, unless the filter names it.
    let (source, given) = match std::env::var("RUST_LOG") {
        Ok(v) => ("RUST_LOG", v),
        Err(_) => ("--log", cli.log.clone()),
    };
    // A filter that does not parse would silently log at another level: a usage mistake.
    if let Err(e) = tracing_subscriber::EnvFilter::try_new(&given) {
        earshot::errln!(
            "earshot: {source} {given:?} is not a log filter ({e}); e.g. info, debug, \
             earshot=debug,warn"
        );
        return ExitCode::from(2);
    }
    let mut spec = given;
    for chatty in ["rustdds", "ros2_client"] {
        if !spec.contains(chatty) {
            spec.push_str(&format!(",{chatty}=error"));
        }
    }
    let filter = tracing_subscriber::EnvFilter::try_new(&spec)
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    use tracing_subscriber::layer::SubscriberExt as _;
    use tracing_subscriber::util::SubscriberInitExt as _;
    // The gate below the filter: only lines that would be logged are counted.
    tracing_subscriber::registry()
        .with(earshot::cli::flood::FloodGate::default())
        .with(filter)
        .with(
            tracing_subscriber::fmt::layer()
                .with_writer(std::io::stderr)
                .with_target(false),
        )
        .init();
    let outcome = resolve(cli.command)
        .map_err(anyhow::Error::from)
        .and_then(earshot::commands::dispatch);
    match outcome {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            earshot::errln!("earshot: {e:#}");
            ExitCode::from(exit_code(&e))
        }
    }
}
