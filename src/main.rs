//! The `velopace` command line: the shell around the pure core.

use clap::{Parser, Subcommand};
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

const REQUEST_HELP: &str = "\
THE REQUEST DOCUMENT (JSON; unknown fields are refused)
  rider        mass_kg (rider + bike), cda_m2 or cda_yaw_table [{yaw_deg, cda_m2}],
               crr 0.004, drivetrain_efficiency 0.976, wheel_inertia_kg_m2 0.14,
               wheel_radius_m 0.311, bearing_losses true, max_lean_deg 40, max_brake_mps2 4
  course       exactly one of:
                 segments  [{length_m, grade, heading_deg?, crr?, corner_radius_m?}]
                 profile   [{distance_m, elevation_m, heading_deg?}]
                 points    [{lat, lon, ele_m}]
                 gpx | tcx a GPX or TCX document as a string
                 file      a .gpx, .tcx, .fit or .json course file, relative to the request
               GPS courses also take resample_m (10) and smoothing_sigma_m (50; 0 = off)
  environment  air_density_kg_m3 (1.225), or temperature_c, pressure_hpa | altitude_m,
               relative_humidity_pct; wind_speed_mps + wind_from_deg (where it blows FROM),
               or wind_by_distance [{start_m, wind_speed_mps, wind_from_deg}]
  limits       mean_power_w, work_j, normalized_power_w, max_power_w, min_power_w,
               peak_30s_w, cp_w + w_prime_j, max_step_w
  options      cue_interval_m (80), start_speed_mps (default: steady flat speed at the
               mean power; 0 = standing start), strategy (optimal | steady_speed | constant),
               max_step_m (10), include_profile (true)
  power        evaluate a given plan instead of computing one: {constant_w}, {per_interval_w: [..]},
               {by_distance_w: [[m, W], ..]} or {by_time_w: [[s, W], ..]}

The plan is printed as JSON on stdout. A request that cannot be taken prints one line,
naming the field by JSON pointer, on stderr and exits with status 2.";

#[derive(Parser)]
#[command(name = "velopace", version, about = "Optimal pacing plans for road time trials")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Compute or evaluate a pacing plan from a request document
    #[command(after_long_help = REQUEST_HELP)]
    Plan {
        /// The request document, or - to read it from standard input
        input: String,
        /// Indent the JSON output
        #[arg(long)]
        pretty: bool,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.command {
        Command::Plan { input, pretty } => match run_plan(&input, pretty) {
            Ok(json) => {
                // A closed pipe (`| head`) is not an error worth a panic.
                let mut out = std::io::stdout().lock();
                match writeln!(out, "{json}") {
                    Ok(()) => ExitCode::SUCCESS,
                    Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => ExitCode::SUCCESS,
                    Err(e) => {
                        eprintln!("velopace: cannot write the plan: {e}");
                        ExitCode::FAILURE
                    }
                }
            }
            Err(message) => {
                eprintln!("velopace: {message}");
                ExitCode::from(2)
            }
        },
    }
}

fn run_plan(input: &str, pretty: bool) -> Result<String, String> {
    let (text, base) = if input == "-" {
        let mut text = String::new();
        std::io::stdin().read_to_string(&mut text).map_err(|e| format!("cannot read standard input: {e}"))?;
        (text, PathBuf::from("."))
    } else {
        let path = Path::new(input);
        let text = std::fs::read_to_string(path).map_err(|e| format!("cannot read {input}: {e}"))?;
        (text, path.parent().map_or_else(|| PathBuf::from("."), Path::to_path_buf))
    };
    let load = |name: &str| -> Result<Vec<u8>, String> {
        let path = base.join(name);
        std::fs::read(&path).map_err(|e| format!("cannot read {}: {e}", path.display()))
    };
    let request = velopace::request::parse(&text).map_err(|e| e.to_string())?;
    let problem = request.into_problem(&load).map_err(|e| e.to_string())?;
    let plan = velopace::strategy::plan(&problem).map_err(|e| e.to_string())?;
    let json = if pretty { serde_json::to_string_pretty(&plan) } else { serde_json::to_string(&plan) };
    json.map_err(|e| format!("cannot write the plan: {e}"))
}
