//! The `velopace` command line: the shell around the pure core.

use clap::{Parser, Subcommand};
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

const REQUEST_HELP: &str = "\
THE REQUEST DOCUMENT (JSON; unknown fields are refused)
  rider        mass_kg (rider + bike), cda_m2 or cda_yaw_table [{yaw_deg, cda_m2}],
               crr 0.004, drivetrain_efficiency 0.976, wheel_inertia_kg_m2 0.14,
               wheel_radius_m 0.311, bearing_losses true, max_lean_deg 40,
               max_lateral_accel_mps2 1.27, max_brake_mps2 4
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
               max_step_m (10), include_profile (true), sensitivity (false: how the time
               moves with CdA, mass, Crr, wind and power, the powers held)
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
        /// Log the optimiser's iterations on stderr (objective, KKT residual,
        /// violation, penalty, step length, QP facts, active-set changes)
        #[arg(long)]
        trace: bool,
        /// Print the plan as this export instead of JSON (as `velopace export` writes it)
        #[arg(long, value_name = "FORMAT")]
        export: Option<String>,
        /// The rider's FTP in watts, for `--export mrc` and `zwo`
        #[arg(long)]
        ftp_w: Option<f64>,
    },
    /// Write a plan (the JSON `velopace plan` prints) as a workout or a
    /// spreadsheet: csv (the intervals), erg (watts), mrc (% of FTP), zwo
    /// (Zwift), fit-workout (Garmin; binary, so redirect it to a file); the
    /// route formats (gpx, tcx-course, fit-course) come from `plan --export`
    Export {
        /// The plan document, or - to read it from standard input
        input: String,
        /// csv, erg, mrc, zwo or fit-workout (gpx, tcx-course and fit-course draw the route: from `velopace plan --export`)
        #[arg(long)]
        format: String,
        /// The rider's FTP in watts (needed by mrc and zwo)
        #[arg(long)]
        ftp_w: Option<f64>,
        /// The workout's name in the file
        #[arg(long, default_value = "plan")]
        name: String,
    },
    /// Recorded rides (FIT, TCX or GPX, also .gz): what a ride holds, and
    /// CdA and Crr calibrated from rides
    Ride {
        #[command(subcommand)]
        command: RideCommand,
    },
    /// Run the HTTP API on SQLite or PostgreSQL (on an empty database: prints a first API key)
    Serve {
        /// Address to listen on
        #[arg(long, env = "VELOPACE_ADDR", default_value = "127.0.0.1:8080")]
        addr: String,
        #[command(flatten)]
        database: DatabaseArg,
        /// Database connections kept open at most
        #[arg(long, env = "VELOPACE_DB_CONNECTIONS", default_value_t = 8, value_parser = clap::value_parser!(u32).range(1..=1000))]
        db_connections: u32,
        /// A PostgreSQL statement still running after this many seconds is cancelled
        #[arg(long, env = "VELOPACE_DB_STATEMENT_TIMEOUT_S", default_value_t = 30, value_parser = clap::value_parser!(u64).range(1..))]
        db_statement_timeout_s: u64,
        /// Worker threads for the engine (default: the number of cores)
        #[arg(long, env = "VELOPACE_WORKERS")]
        workers: Option<usize>,
        /// Plans that may wait for a worker before requests get 503
        #[arg(long, env = "VELOPACE_QUEUE", default_value_t = 32)]
        queue: usize,
        /// A plan still running after this many seconds is cancelled
        #[arg(long, env = "VELOPACE_PLAN_TIME_LIMIT_S", default_value_t = 60)]
        plan_time_limit_s: u64,
        /// A batch item this server plans stays its own this many seconds after its
        /// last renewal; replicas take the items of a server that died after this
        #[arg(long, env = "VELOPACE_BATCH_LEASE_S", default_value_t = 30)]
        batch_lease_s: u64,
        /// Allow browser front ends on this origin (https://host[:port], or * for any) to
        /// call the API; repeat for several. Off by default
        #[arg(long = "cors-origin", env = "VELOPACE_CORS_ORIGINS", value_delimiter = ',')]
        cors_origins: Vec<String>,
        /// Require this key (Authorization: Bearer) on /metrics
        #[arg(long, env = "VELOPACE_METRICS_KEY", hide_env_values = true)]
        metrics_key: Option<String>,
        /// A request body still arriving after this many seconds is refused (408)
        #[arg(long, env = "VELOPACE_BODY_DEADLINE_S", default_value_t = 60)]
        body_deadline_s: u64,
        /// Open connections at most; at the limit the longest-idle one is closed
        #[arg(long, env = "VELOPACE_MAX_CONNECTIONS", default_value_t = 512)]
        max_connections: usize,
        /// A connection that sends no complete request header for this many
        /// seconds (after opening or after its last answer) is closed
        #[arg(long, env = "VELOPACE_HEADER_TIMEOUT_S", default_value_t = 10)]
        header_timeout_s: u64,
        /// After SIGTERM or Ctrl-C, requests in progress get this many seconds to finish
        #[arg(long, env = "VELOPACE_SHUTDOWN_GRACE_S", default_value_t = 30)]
        shutdown_grace_s: u64,
    },
    /// Manage API keys
    Keys {
        #[command(subcommand)]
        command: KeysCommand,
    },
}

#[derive(Subcommand)]
enum KeysCommand {
    /// Create an account (with the bundled example courses) and a new key; print the key (once, alone on stdout)
    Create {
        /// A name for the account and its key
        #[arg(long)]
        name: String,
        #[command(flatten)]
        database: DatabaseArg,
    },
    /// List every account's keys (account id and name, key id and name, created; never the keys themselves)
    List {
        #[command(flatten)]
        database: DatabaseArg,
    },
    /// Add a key to an existing account; print the key (once, alone on stdout)
    Add {
        /// The account's id, as `keys list` shows it
        #[arg(long)]
        account: i64,
        /// A name for the key
        #[arg(long)]
        name: String,
        #[command(flatten)]
        database: DatabaseArg,
    },
    /// Revoke a key by its id (never an account's last: add another first)
    Revoke {
        /// The key's id, as `keys list` and `GET /v1/keys` show it
        id: i64,
        #[command(flatten)]
        database: DatabaseArg,
    },
}

#[derive(clap::Args)]
struct DatabaseArg {
    /// SQLite database file (sqlite: URLs are taken too), or a postgres:// URL
    #[arg(long = "database", env = "DATABASE_URL", default_value = "velopace.db", hide_env_values = true)]
    database: String,
}

impl DatabaseArg {
    fn database(&self) -> velopace::service::store::Database {
        velopace::service::store::Database::parse(&self.database)
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.command {
        Command::Serve {
            addr,
            database,
            db_connections,
            db_statement_timeout_s,
            workers,
            queue,
            plan_time_limit_s,
            batch_lease_s,
            cors_origins,
            metrics_key,
            body_deadline_s,
            max_connections,
            header_timeout_s,
            shutdown_grace_s,
        } => {
            let config = velopace::service::Config {
                database: database.database(),
                pooling: velopace::service::store::Pooling {
                    max_connections: db_connections,
                    statement_timeout: std::time::Duration::from_secs(db_statement_timeout_s),
                },
                workers: workers.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, usize::from)),
                queue,
                plan_time_limit: std::time::Duration::from_secs(plan_time_limit_s),
                batch_lease: std::time::Duration::from_secs(batch_lease_s.max(1)),
                body_deadline: std::time::Duration::from_secs(body_deadline_s.max(1)),
                metrics_key: metrics_key.filter(|k| !k.is_empty()),
                cors_origins,
            };
            let limits = velopace::service::connections::ConnectionLimits {
                max_connections: max_connections.max(1),
                header_read_timeout: std::time::Duration::from_secs(header_timeout_s.max(1)),
                shutdown_grace: std::time::Duration::from_secs(shutdown_grace_s),
            };
            exit_on(runtime().and_then(|rt| rt.block_on(serve(&addr, config, limits))))
        }
        Command::Keys { command } => exit_on(runtime().and_then(|rt| rt.block_on(keys(command)))),
        Command::Export { input, format, ftp_w, name } => exit_on(run_export(&input, &format, ftp_w, name)),
        Command::Ride { command } => exit_on(run_ride(command)),
        Command::Plan { input, trace, export: Some(format), ftp_w, .. } => {
            exit_on(export_format(&format, "--export").and_then(|format| Ok((format, make_plan(&input, trace)?))).and_then(
                |(format, (problem, plan))| {
                    write_export(&velopace::export::Timeline::of(&plan), format, "plan".into(), ftp_w, Some(&problem.course))
                },
            ))
        }
        Command::Plan { input, pretty, trace, export: None, .. } => match run_plan(&input, pretty, trace) {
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

fn run_plan(input: &str, pretty: bool, trace: bool) -> Result<String, String> {
    let (_, plan) = make_plan(input, trace)?;
    let json = if pretty { serde_json::to_string_pretty(&plan) } else { serde_json::to_string(&plan) };
    json.map_err(|e| format!("cannot write the plan: {e}"))
}

/// The plan a request file (or `-`) asks for, its warnings on stderr.
fn make_plan(input: &str, trace: bool) -> Result<(velopace::problem::Problem, velopace::plan::Plan), String> {
    if trace {
        tracing_subscriber::fmt().with_max_level(tracing::Level::DEBUG).with_writer(std::io::stderr).with_ansi(false).init();
    } else if std::env::var_os("VELOPACE_LOG").is_some() {
        init_logging();
    }
    let text = read_input(input)?;
    let base =
        if input == "-" { PathBuf::from(".") } else { Path::new(input).parent().map_or_else(|| PathBuf::from("."), Path::to_path_buf) };
    let load = |name: &str| -> Result<Vec<u8>, String> {
        let path = base.join(name);
        std::fs::read(&path).map_err(|e| format!("cannot read {}: {e}", path.display()))
    };
    let request = velopace::request::parse(&text).map_err(|e| e.to_string())?;
    let problem = request.into_problem(&load).map_err(|e| e.to_string())?;
    let plan = velopace::strategy::plan(&problem).map_err(|e| e.to_string())?;
    for warning in &plan.warnings {
        eprintln!("velopace: warning: {warning}");
    }
    Ok((problem, plan))
}

fn run_export(input: &str, format: &str, ftp_w: Option<f64>, name: String) -> Result<(), String> {
    let format = export_format(format, "--format")?;
    if format.needs_route() {
        return Err(format!(
            "--format: {format} draws the route, which a plan document does not hold: use `velopace plan REQUEST --export {format}`"
        ));
    }
    let text = read_input(input)?;
    let timeline: velopace::export::Timeline = serde_json::from_str(&text).map_err(|e| format!("{input}: not a plan document: {e}"))?;
    write_export(&timeline, format, name, ftp_w, None)
}

#[derive(Subcommand)]
enum RideCommand {
    /// A ride's samples, pauses, stops, moving time and power figures, as JSON
    Summary {
        /// The ride file; its format from the name (.fit, .tcx, .gpx, each also .gz)
        input: String,
        /// Critical power, W (with --w-prime-j: the lowest W′ balance)
        #[arg(long, requires = "w_prime_j")]
        cp_w: Option<f64>,
        /// W′, J (with --cp-w)
        #[arg(long, requires = "cp_w")]
        w_prime_j: Option<f64>,
        /// Add the time series (time, distance, altitude, speed, power, cadence, heart rate, temperature)
        #[arg(long)]
        series: bool,
        /// Indent the JSON output
        #[arg(long)]
        pretty: bool,
    },
    /// CdA and Crr of the rider from one or more rides by virtual elevation, as JSON
    Calibrate {
        /// The ride files (.fit, .tcx, .gpx, each also .gz), of one rider and bike
        #[arg(required = true)]
        inputs: Vec<String>,
        #[command(flatten)]
        day: RideDay,
        /// The Crr to hold when the rides cannot tell it from CdA (default: rider.crr in --with, else 0.004)
        #[arg(long)]
        crr: Option<f64>,
        /// Estimate a constant wind (speed and direction) as well
        #[arg(long)]
        wind: bool,
        /// Indent the JSON output
        #[arg(long)]
        pretty: bool,
    },
    /// Predict rides from their own recorded power and compare with their
    /// moving times: per ride, and the mean and mean absolute error over several
    Predict {
        /// The ride files (.fit, .tcx, .gpx, each also .gz)
        #[arg(required = true)]
        inputs: Vec<String>,
        #[command(flatten)]
        day: RideDay,
        /// Drag area, m² (or rider.cda_m2 or cda_yaw_table in --with)
        #[arg(long)]
        cda_m2: Option<f64>,
        /// Rolling resistance coefficient (default 0.004)
        #[arg(long)]
        crr: Option<f64>,
        /// Wind speed, m/s (with --wind-from-deg)
        #[arg(long, requires = "wind_from_deg")]
        wind_speed_mps: Option<f64>,
        /// Where the wind blows from, degrees
        #[arg(long, requires = "wind_speed_mps")]
        wind_from_deg: Option<f64>,
        /// Place the recorded power by distance (the default: it cannot run out) or by time
        #[arg(long, value_enum, default_value_t = Placement::Distance)]
        by: Placement,
        /// Indent the JSON output
        #[arg(long)]
        pretty: bool,
    },
    /// The sharp bends of rides (where, how sharp, how tight, how fast the
    /// rider took them) and the lateral-acceleration limit fitted to them, as JSON
    Corners {
        /// The ride files (.fit, .tcx, .gpx, each also .gz), with positions and speeds
        #[arg(required = true)]
        inputs: Vec<String>,
        /// Indent the JSON output
        #[arg(long)]
        pretty: bool,
    },
}

/// The rider and day of the rides, as `ride calibrate` and `ride predict` take them.
#[derive(clap::Args)]
struct RideDay {
    /// Rider + bike mass, kg (or rider.mass_kg in --with)
    #[arg(long)]
    mass_kg: Option<f64>,
    /// Drivetrain efficiency (default 0.976)
    #[arg(long)]
    drivetrain_efficiency: Option<f64>,
    /// Air density, kg/m³ (default: the --with environment's, else from each ride's temperature and altitude)
    #[arg(long)]
    air_density_kg_m3: Option<f64>,
    /// A JSON document (a file, or - for standard input) with `rider` and
    /// `environment` members as a plan request has them; the options here
    /// override its members
    #[arg(long, value_name = "FILE|-")]
    with: Option<String>,
    /// Use each ride from this many seconds after its first sample
    #[arg(long, value_name = "S")]
    from_s: Option<f64>,
    /// Use each ride up to this many seconds after its first sample
    #[arg(long, value_name = "S")]
    to_s: Option<f64>,
}

/// The members of an environment that set the air density.
const DENSITY_MEMBERS: [&str; 5] = ["air_density_kg_m3", "temperature_c", "pressure_hpa", "altitude_m", "relative_humidity_pct"];

impl RideDay {
    /// The ride in `input`, cut to `--from-s`..`--to-s`.
    fn ride(&self, input: &str) -> Result<velopace::ride::Recording, String> {
        let recording = read_ride(input)?;
        if self.from_s.is_none() && self.to_s.is_none() {
            return Ok(recording);
        }
        let (from, to) = (self.from_s.unwrap_or(0.0), self.to_s.unwrap_or(f64::INFINITY));
        if !(from.is_finite() && from >= 0.0 && to > from) {
            return Err(format!("--from-s, --to-s: need 0 <= from < to (got {from} and {to})"));
        }
        recording.window(from, to).map_err(|e| format!("{input}: {e}"))
    }

    /// The rider and environment documents: those of `--with`, with the
    /// options laid over them.
    fn documents(&self) -> Result<(serde_json::Value, serde_json::Value), String> {
        let mut doc = match &self.with {
            Some(input) => {
                let text = read_input(input)?;
                serde_json::from_str::<serde_json::Value>(&text).map_err(|e| format!("--with: not JSON: {e}"))?
            }
            None => serde_json::json!({}),
        };
        let members = doc.as_object_mut().ok_or("--with: must be a JSON object")?;
        if let Some(other) = members.keys().find(|k| *k != "rider" && *k != "environment") {
            return Err(format!("--with: /{other}: only rider and environment are read"));
        }
        let mut rider = members.remove("rider").unwrap_or_else(|| serde_json::json!({}));
        let mut environment = members.remove("environment").unwrap_or_else(|| serde_json::json!({}));
        if !rider.is_object() || !environment.is_object() {
            return Err("--with: rider and environment must be objects".into());
        }
        if let Some(m) = self.mass_kg {
            rider["mass_kg"] = in_range("--mass-kg", m, (10.0, 500.0))?.into();
        }
        if rider.get("mass_kg").is_none() {
            return Err("--mass-kg (or rider.mass_kg in --with) is needed".into());
        }
        if let Some(e) = self.drivetrain_efficiency {
            rider["drivetrain_efficiency"] = in_range("--drivetrain-efficiency", e, (0.5, 1.0))?.into();
        }
        if let Some(rho) = self.air_density_kg_m3 {
            in_range("--air-density-kg-m3", rho, velopace::ride::AIR_DENSITY_RANGE_KG_M3)?;
            let env = environment.as_object_mut().ok_or("--with: environment must be an object")?;
            env.retain(|k, _| !DENSITY_MEMBERS.contains(&k.as_str()));
            env.insert("air_density_kg_m3".into(), rho.into());
        }
        Ok((rider, environment))
    }
}

/// Whether `environment` says what the air density is.
fn sets_density(environment: &serde_json::Value) -> bool {
    DENSITY_MEMBERS.iter().any(|m| environment.get(m).is_some())
}

/// The rider and environment documents checked as a plan request checks
/// them (an out-of-range member is refused by name).
fn checked_day(rider: &serde_json::Value, environment: &serde_json::Value) -> Result<velopace::problem::Problem, String> {
    let mut rider = rider.clone();
    if rider.get("cda_m2").is_none() && rider.get("cda_yaw_table").is_none() {
        // Calibration finds CdA: any valid one stands in for the check.
        rider["cda_m2"] = 0.3.into();
    }
    let request = serde_json::json!({
        "rider": rider,
        "environment": environment,
        "course": {"segments": [{"length_m": 100, "grade": 0, "heading_deg": 0}]},
        "power": {"constant_w": 100},
    });
    velopace::request::parse(&request.to_string()).and_then(|r| r.into_problem(&velopace::request::no_files)).map_err(|e| e.to_string())
}

/// `--by` of `velopace ride predict`.
#[derive(Clone, Copy, clap::ValueEnum)]
enum Placement {
    Distance,
    Time,
}

/// The ride in the file `input`.
fn read_ride(input: &str) -> Result<velopace::ride::Recording, String> {
    let format = velopace::course::formats::FileFormat::from_path(input)
        .ok_or_else(|| format!("{input}: name a .fit, .tcx or .gpx file (each also .gz)"))?;
    let bytes = std::fs::read(input).map_err(|e| format!("cannot read {input}: {e}"))?;
    velopace::ride::read(format, &bytes).map_err(|e| format!("{input}: {e}"))
}

/// Prints `value` as JSON on stdout (a closed pipe is no error).
fn print_json(value: &impl serde::Serialize, pretty: bool) -> Result<(), String> {
    let json = if pretty { serde_json::to_string_pretty(value) } else { serde_json::to_string(value) };
    let json = json.map_err(|e| format!("cannot write the answer: {e}"))?;
    let mut out = std::io::stdout().lock();
    match writeln!(out, "{json}") {
        Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => Err(format!("cannot write the answer: {e}")),
        _ => Ok(()),
    }
}

/// A number from the command line within its range, or the flag's one-line refusal.
fn in_range(flag: &str, value: f64, (low, high): (f64, f64)) -> Result<f64, String> {
    if value.is_finite() && (low..=high).contains(&value) {
        Ok(value)
    } else {
        Err(format!("{flag}: must be between {low} and {high} (got {value})"))
    }
}

fn run_ride(command: RideCommand) -> Result<(), String> {
    match command {
        RideCommand::Summary { input, cp_w, w_prime_j, series, pretty } => {
            let w_prime = match cp_w.zip(w_prime_j) {
                Some((cp, wp)) => Some((in_range("--cp-w", cp, (50.0, 1000.0))?, in_range("--w-prime-j", wp, (1000.0, 100_000.0))?)),
                None => None,
            };
            let recording = read_ride(&input)?;
            print_json(&velopace::ride::RideReport::of(&recording, w_prime, series), pretty)
        }
        RideCommand::Calibrate { inputs, day, crr, wind, pretty } => {
            let (rider, environment) = day.documents()?;
            let problem = checked_day(&rider, &environment)?;
            let has = |m: &str| environment.get(m).is_some();
            if has("wind_by_distance") {
                return Err("--with: /environment/wind_by_distance: a calibration takes one constant wind".into());
            }
            let known_wind = match (environment.get("wind_speed_mps"), environment.get("wind_from_deg")) {
                (Some(speed), Some(from)) => Some((speed.as_f64().unwrap_or(0.0), from.as_f64().unwrap_or(0.0))),
                _ => None,
            };
            if wind && known_wind.is_some() {
                return Err("--wind: the --with environment gives the wind already; give one or the other".into());
            }
            // The day's density: given, or from weather with a pressure or an
            // altitude; from a temperature alone, at each ride's own altitude.
            let (air_density_kg_m3, air_density_from, weather) = if has("air_density_kg_m3") {
                (Some(problem.environment.air_density_kg_m3), None, None)
            } else if has("pressure_hpa") || has("altitude_m") {
                (Some(problem.environment.air_density_kg_m3), Some("the given weather".to_owned()), None)
            } else if has("temperature_c") || has("relative_humidity_pct") {
                let number = |m: &str, default: f64| environment.get(m).and_then(|v| v.as_f64()).unwrap_or(default);
                (None, None, Some((number("temperature_c", 15.0), number("relative_humidity_pct", 0.0) / 100.0)))
            } else {
                (None, None, None)
            };
            let rider_crr = rider.get("crr").and_then(|c| c.as_f64());
            let rider = &problem.rider;
            let crr_prior = in_range("--crr", crr.or(rider_crr).unwrap_or(0.004), velopace::ride::CRR_PRIOR_RANGE)?;
            let calibration = velopace::ride::CalibrationInputs {
                air_density_kg_m3: air_density_kg_m3
                    .map(|r| in_range("air density", r, velopace::ride::AIR_DENSITY_RANGE_KG_M3))
                    .transpose()?,
                air_density_from,
                weather,
                fit_wind: wind,
                known_wind,
                ..velopace::ride::CalibrationInputs::for_rider(rider, crr_prior)
            };
            let recordings = inputs.iter().map(|i| day.ride(i)).collect::<Result<Vec<_>, _>>()?;
            let found = velopace::ride::calibrate(&recordings, &calibration).map_err(|e| match e {
                velopace::ride::CalibrationError::Unusable { ride, what } => format!("{}: {what}", inputs[ride]),
                other => other.to_string(),
            })?;
            print_json(&found, pretty)
        }
        RideCommand::Predict { inputs, day, cda_m2, crr, wind_speed_mps, wind_from_deg, by, pretty } => {
            let (mut rider, given_environment) = day.documents()?;
            if let Some(cda) = cda_m2 {
                rider["cda_m2"] = cda.into();
                if let Some(r) = rider.as_object_mut() {
                    r.remove("cda_yaw_table");
                }
            }
            if rider.get("cda_m2").is_none() && rider.get("cda_yaw_table").is_none() {
                return Err("--cda-m2 (or rider.cda_m2 in --with) is needed".into());
            }
            if let Some(c) = crr {
                rider["crr"] = c.into();
            }
            // Checked before any ride is read, so that a fault is the document's, not a ride's.
            checked_day(&rider, &given_environment)?;
            let by = match by {
                Placement::Distance => velopace::ride::PowerPlacement::Distance,
                Placement::Time => velopace::ride::PowerPlacement::Time,
            };
            let mut rides = Vec::new();
            for input in &inputs {
                let recording = day.ride(input)?;
                let mut environment = given_environment.clone();
                if !sets_density(&environment) {
                    environment["air_density_kg_m3"] = velopace::ride::air_density(&recording).0.into();
                }
                if let (Some(speed), Some(from)) = (wind_speed_mps, wind_from_deg) {
                    if let Some(env) = environment.as_object_mut() {
                        env.remove("wind_by_distance");
                    }
                    environment["wind_speed_mps"] = speed.into();
                    environment["wind_from_deg"] = from.into();
                }
                // The rider and environment go through the request's own validation:
                // an out-of-range value is refused naming the member.
                let prediction = velopace::ride::predict(&recording, &rider, &environment, by).map_err(|e| format!("{input}: {e}"))?;
                rides.push((input.clone(), prediction));
            }
            if let [(_, only)] = &rides[..] {
                return print_json(only, pretty);
            }
            let errors: Vec<f64> = rides.iter().map(|(_, p)| p.error_pct).collect();
            let n = errors.len() as f64;
            let report = serde_json::json!({
                "rides": rides.iter().map(|(file, p)| {
                    let mut v = serde_json::to_value(p).unwrap_or_default();
                    v["file"] = file.as_str().into();
                    v
                }).collect::<Vec<_>>(),
                "mean_error_pct": errors.iter().sum::<f64>() / n,
                "mean_absolute_error_pct": errors.iter().map(|e| e.abs()).sum::<f64>() / n,
            });
            print_json(&report, pretty)
        }
        RideCommand::Corners { inputs, pretty } => {
            let mut rides = Vec::new();
            let mut all = Vec::new();
            for input in &inputs {
                let found = velopace::ride::corners::bends(&read_ride(input)?).map_err(|e| format!("{input}: {e}"))?;
                all.extend_from_slice(&found.bends);
                let mut v = serde_json::to_value(&found).unwrap_or_default();
                v["file"] = input.as_str().into();
                rides.push(v);
            }
            print_json(&serde_json::json!({"rides": rides, "fit": velopace::ride::corners::fit(&all)}), pretty)
        }
    }
}

/// An export format named on the command line.
fn export_format(name: &str, flag: &str) -> Result<velopace::export::ExportFormat, String> {
    name.parse().map_err(|e: velopace::export::ExportError| format!("{flag}: {e}"))
}

/// Writes the export of `timeline` to standard output.
fn write_export(
    timeline: &velopace::export::Timeline,
    format: velopace::export::ExportFormat,
    name: String,
    ftp_w: Option<f64>,
    course: Option<&velopace::course::Course>,
) -> Result<(), String> {
    use velopace::export::{ExportError, ExportOptions, export};
    let file = export(timeline, format, &ExportOptions { name, ftp_w, course }).map_err(|e| match e {
        ExportError::FtpNeeded(_) | ExportError::FtpOutOfRange(_) => format!("--ftp-w: {e}"),
        other => other.to_string(),
    })?;
    let mut out = std::io::stdout().lock();
    match out.write_all(&file).and_then(|()| out.flush()) {
        Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => Err(format!("cannot write the export: {e}")),
        _ => Ok(()),
    }
}

/// The text of a file, or of standard input for `-`.
fn read_input(input: &str) -> Result<String, String> {
    if input == "-" {
        let mut text = String::new();
        std::io::stdin().read_to_string(&mut text).map_err(|e| format!("cannot read standard input: {e}"))?;
        Ok(text)
    } else {
        std::fs::read_to_string(input).map_err(|e| format!("cannot read {input}: {e}"))
    }
}

fn runtime() -> Result<tokio::runtime::Runtime, String> {
    tokio::runtime::Builder::new_multi_thread().enable_all().build().map_err(|e| format!("cannot start the runtime: {e}"))
}

fn exit_on(result: Result<(), String>) -> ExitCode {
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(message) => {
            eprintln!("velopace: {message}");
            ExitCode::from(2)
        }
    }
}

/// Logs to stderr at `VELOPACE_LOG` (error, warn, info — the default —, debug, trace).
fn init_logging() {
    let level = std::env::var("VELOPACE_LOG").ok().and_then(|l| l.parse().ok()).unwrap_or(tracing::Level::INFO);
    tracing_subscriber::fmt().with_max_level(level).with_writer(std::io::stderr).with_ansi(false).init();
}

async fn serve(
    addr: &str,
    config: velopace::service::Config,
    limits: velopace::service::connections::ConnectionLimits,
) -> Result<(), String> {
    init_logging();
    let service = velopace::service::Service::start(config).await.map_err(|e| e.to_string())?;
    if let Some((key, courses)) = &service.first_key {
        println!("api key: {key}");
        for (name, id) in courses {
            println!("course {name}: {id}");
        }
    }
    let listener = tokio::net::TcpListener::bind(addr).await.map_err(|e| format!("cannot listen on {addr}: {e}"))?;
    let bound = listener.local_addr().map_or_else(|_| addr.to_owned(), |a| a.to_string());
    tracing::info!(
        addr = %bound,
        replica = service.replica(),
        workers = service.app.config.workers,
        queue = service.app.config.queue,
        max_connections = limits.max_connections,
        "listening"
    );
    velopace::service::connections::serve(listener, service.router(), limits, shutdown_signal()).await;
    tracing::info!("finishing in-flight work");
    service.shutdown().await;
    Ok(())
}

/// Ctrl-C or SIGTERM.
async fn shutdown_signal() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    #[cfg(unix)]
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! {
        () = ctrl_c => {}
        () = term => {}
    }
}

/// The operator's key commands, on the database directly (the server may
/// be running: SQLite takes both).
async fn keys(command: KeysCommand) -> Result<(), String> {
    use velopace::service::store::{KeyRevocation, Store};
    let database = match &command {
        KeysCommand::Create { database, .. }
        | KeysCommand::List { database }
        | KeysCommand::Add { database, .. }
        | KeysCommand::Revoke { database, .. } => database.database(),
    };
    if let KeysCommand::Create { name, .. } | KeysCommand::Add { name, .. } = &command
        && let Some(reason) = velopace::service::name_problem(name)
    {
        return Err(format!("--name {reason}"));
    }
    let store = Store::connect(&database).await.map_err(|e| format!("cannot open {database}: {e}"))?;
    let db = |e: sqlx::Error| format!("database: {e}");
    let outcome = match command {
        KeysCommand::Create { name, .. } => {
            velopace::service::create_account(&store, &name).await.map_err(|e| e.to_string()).map(|(key, _courses)| println!("{key}"))
        }
        KeysCommand::List { .. } => store.all_keys().await.map_err(db).map(|keys| {
            println!("account\taccount name\tkey id\tkey name\tcreated");
            for k in keys {
                println!("{}\t{}\t{}\t{}\t{}", k.account_id, k.account_name, k.id, k.name, k.created_at);
            }
        }),
        KeysCommand::Add { account, name, .. } => match store.account_exists(account).await.map_err(db) {
            Ok(true) => velopace::service::accounts::add_key(&store, account, &name).await.map_err(db).map(|(key, _)| println!("{key}")),
            Ok(false) => Err(format!("no account {account} (see `velopace keys list`)")),
            Err(e) => Err(e),
        },
        KeysCommand::Revoke { id, .. } => match store.account_of_key_id(id).await.map_err(db) {
            Ok(Some(account)) => match store.delete_key(account, id).await.map_err(db) {
                Ok(KeyRevocation::Revoked) => Ok(()),
                Ok(KeyRevocation::NotFound) => Err(format!("no key {id}")),
                Ok(KeyRevocation::LastKey) => Err(format!(
                    "key {id} is account {account}'s only key: add another first (`velopace keys add --account {account} --name …`)"
                )),
                Err(e) => Err(e),
            },
            Ok(None) => Err(format!("no key {id} (see `velopace keys list`)")),
            Err(e) => Err(e),
        },
    };
    store.close().await;
    outcome
}
