//! `orca-fuzz`: the decoders under the mutation fuzzer (see the library's documentation).
//!
//!     cargo run --profile fuzz -p fuzz -- --cases 1000000

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use clap::Parser;
use fuzz::Target;

/// A decode that takes longer than this is a hang.
const HANG: Duration = Duration::from_secs(1);

#[derive(Parser)]
#[command(about = "Fuzz orca-swarm's decoders: messages, batches, .fis files, scenarios")]
struct Args {
    /// `message`, `batch`, `fis`, `scenario` or `all`.
    #[arg(long, default_value = "all")]
    target: String,
    /// Inputs per target.
    #[arg(long, default_value_t = 1_000_000)]
    cases: u64,
    /// Seed of the mutations (a run is repeatable).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// The corpus: a directory per target of seed inputs (default: the repository's).
    #[arg(long)]
    corpus: Option<PathBuf>,
    /// Write the built-in seeds as a corpus here, and stop.
    #[arg(long)]
    write_corpus: Option<PathBuf>,
    /// Write every input that panicked here.
    #[arg(long, default_value = "fuzz/crashes")]
    crashes: PathBuf,
}

fn main() -> ExitCode {
    let args = Args::parse();
    if let Some(dir) = &args.write_corpus {
        return match fuzz::write_corpus(dir) {
            Ok(count) => {
                println!("wrote {count} seeds under {}", dir.display());
                ExitCode::SUCCESS
            }
            Err(error) => {
                eprintln!("orca-fuzz: {error}");
                ExitCode::FAILURE
            }
        };
    }
    let targets: Vec<Target> = match args.target.as_str() {
        "all" => Target::ALL.to_vec(),
        name => match Target::from_name(name) {
            Some(target) => vec![target],
            None => {
                eprintln!("orca-fuzz: no target `{name}` (message, batch, fis, scenario or all)");
                return ExitCode::FAILURE;
            }
        },
    };
    let corpus_dir = args
        .corpus
        .clone()
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("corpus"));
    let mut failed = false;
    println!("| target | corpus | cases | accepted | panics | slowest (us) | took (s) |");
    println!("|---|---|---|---|---|---|---|");
    for target in targets {
        let corpus = match fuzz::corpus(target, Some(&corpus_dir)) {
            Ok(corpus) => corpus,
            Err(error) => {
                eprintln!("orca-fuzz: {error}");
                return ExitCode::FAILURE;
            }
        };
        let outcome = fuzz::fuzz(target, &corpus, args.cases, args.seed, |done| {
            eprint!("\r{}: {done}", target.name())
        });
        eprint!("\r");
        println!(
            "| {} | {} | {} | {} | {} | {} | {:.1} |",
            target.name(),
            corpus.len(),
            outcome.cases,
            outcome.accepted,
            outcome.panics.len(),
            outcome.slowest.0.as_micros(),
            outcome.elapsed.as_secs_f64()
        );
        if !outcome.panics.is_empty() {
            failed = true;
            let _ = std::fs::create_dir_all(&args.crashes);
            for (index, input) in outcome.panics.iter().enumerate().take(100) {
                let path = args.crashes.join(format!("{}-{index:03}", target.name()));
                if std::fs::write(&path, input).is_ok() {
                    eprintln!("orca-fuzz: {} panicked on {}", target.name(), path.display());
                }
            }
        }
        if outcome.slowest.0 > HANG {
            failed = true;
            let path = args.crashes.join(format!("{}-slowest", target.name()));
            let _ = std::fs::create_dir_all(&args.crashes);
            let _ = std::fs::write(&path, &outcome.slowest.1);
            eprintln!(
                "orca-fuzz: {} took {:?} on {}",
                target.name(),
                outcome.slowest.0,
                path.display()
            );
        }
    }
    if failed { ExitCode::FAILURE } else { ExitCode::SUCCESS }
}
