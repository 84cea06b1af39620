//! `wristemg run`: the real-time engine, sample by sample, from a source to one or more sinks.
//!
//! Wiring: the trained models become [`ChainModel`]s, the controller is built from
//! `--config` (or the defaults), and [`run_threads`] runs the source and each sink on their
//! own thread around the engine (bounded lock-free queues, drops counted, never blocking; see
//! `wristemg-stream`).

use super::read_args::ReadArgs;
use anyhow::{Result, bail};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use wristemg_control::{Controller, ControllerConfig};
use wristemg_core::Hand;
use wristemg_pipeline::{Model, Progress, Task};
use wristemg_stream::sink::{CsvSink, JsonLinesSink, RecordSink, UdpSink};
#[cfg(feature = "lsl")]
use wristemg_stream::source::TappedSource;
use wristemg_stream::source::{
    FnSource, ReaderSource, ReplaySource, Source, StreamFormat, UdpSource,
};
use wristemg_stream::spec::{SinkSpec, SourceSpec};
use wristemg_stream::{
    ChainModel, Engine, EngineConfig, IpNet, MAX_QUEUE, RunOptions, RunReport, Sample, SampleModel,
    StopReason, run_threads,
};

/// Arguments of `wristemg run`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The gesture-recognition model (from `wristemg train --task gr`).
    #[arg(long, value_name = "MODEL")]
    pub gr_model: Option<PathBuf>,
    /// The force-estimation model (from `wristemg train --task fe`). Without it there is no
    /// force estimate and the torque stays 0 (the commanded DoF and direction still flow).
    #[arg(long, value_name = "MODEL")]
    pub fe_model: Option<PathBuf>,
    /// A calibration file (from `wristemg calibrate`): its normalisation constants replace
    /// the models' for a new wearer, without retraining (with the rest levels of a force
    /// model, or the adaptation of a model trained with `--calibration-s`, when the file
    /// was computed for that model). Give it once per model, at most twice: a file that
    /// names a model checksum (adaptation or rest levels) applies to the given model with
    /// that checksum only; a file of constants only applies, as with a single file, to
    /// every given model that no other file calibrates, and must fit each of them. Refused,
    /// naming the file: a file that fits no given model, two files for one model, a file
    /// of constants only when the other files calibrate every given model.
    #[arg(long, value_name = "FILE")]
    pub calibration: Vec<PathBuf>,
    /// Where samples come from: `replay:FILE` (any recording wristemg reads), `stdin` (CSV
    /// lines `t,emg1..emgK[,force]`, at most 4096 bytes each), `stdin:binary` (binary frames,
    /// see the stream crate's PROTOCOL.md), `udp:PORT` (bound on 127.0.0.1) or
    /// `udp:HOST:PORT` (one binary frame per datagram; only loopback senders and those of
    /// `--allow-from` count), `sim` or `sim:SEED` (the simulator, live: one subject's
    /// right-forearm protocol, endlessly), `myo:PORT` (a Myo Armband through its BLED112
    /// dongle), `lsl:NAME` or `lsl:type=TYPE` (a Lab Streaming Layer stream found by its name
    /// or content type, e.g. `lsl:type=EMG`; needs a build with `--features lsl`).
    #[arg(long, value_name = "SRC")]
    pub source: SourceSpec,
    /// Publish the EMG this run receives (and the force, when the source has one: a replay
    /// with a force column, sim, myo with --force) as Lab Streaming Layer streams: type EMG
    /// named NAME (default `wristemg`), type Force named NAME-force. Samples go out as the
    /// source hands them to the engine, through a queue that never holds the engine up (a
    /// full queue drops and counts; the counts are printed at the end). Needs a build with
    /// `--features lsl`.
    #[arg(long, value_name = "NAME", num_args = 0..=1,
          default_missing_value = super::lsl::DEFAULT_RUN_OUTLET,
          value_parser = super::lsl::parse_outlet_name)]
    pub lsl_out: Option<String>,
    /// With an `lsl:` source: how long to look for the stream, s, and how long it may then
    /// stay silent before the source gives up (the run ends with exit code 4). An armed
    /// controller faults much sooner: its watchdog (100 ms by default) latches `stalled`
    /// with zero torque.
    #[arg(long, default_value_t = 10.0, value_name = "S")]
    pub lsl_timeout: f64,
    /// Measured force next to a `myo:` source: `godirect:DEVICE`, a Go Direct hand
    /// dynamometer on a hidraw node (e.g. `godirect:/dev/hidraw0`). Its force, put on the
    /// armband's clock, is each record's `force_meas`; losing it is a fault (zero torque),
    /// like losing the armband.
    #[arg(long, value_name = "godirect:DEVICE", value_parser = parse_force)]
    pub force: Option<PathBuf>,
    /// The dynamometer's sampling period, ms (1 to 1000).
    #[arg(long, default_value_t = 10, value_name = "MS",
          value_parser = clap::value_parser!(u32).range(1..=1000))]
    pub force_period_ms: u32,
    /// Where records go (repeatable): `stdout` (JSON lines), `udp:HOST:PORT` (one JSON object
    /// per datagram), `csv:FILE`. Default: stdout.
    #[arg(long, value_name = "SNK")]
    pub sink: Vec<SinkSpec>,
    /// Pace of `replay:` and `sim`: `1` real time (default), any factor (`2` = twice as
    /// fast), or `max` as fast as the engine takes them (lossless for replay).
    #[arg(long, default_value = "1", value_name = "1|max|FACTOR")]
    pub speed: String,
    /// With `--speed max` on a replay, a progress bar counts the samples on stderr when it
    /// is a terminal; `--quiet` turns it off.
    #[command(flatten)]
    pub quiet: super::progress::QuietArg,
    /// Controller configuration (TOML, see crates/control/controller.example.toml). Default:
    /// the built-in defaults with `sample_rate_hz` set to the source's rate.
    #[arg(long, value_name = "TOML")]
    pub config: Option<PathBuf>,
    /// Arm the controller: it starts disabled (zero torque) and is enabled once, at the first
    /// sample for which every model's window is full. Without this flag the controller stays
    /// disabled: the post-processed gesture is still reported, the torque stays 0.
    #[arg(long)]
    pub enable: bool,
    /// Sample rate of `stdin` and `udp:` sources, Hz (replay uses the recording's, sim 200).
    #[arg(long, default_value_t = 200.0, value_name = "HZ")]
    pub rate: f64,
    /// A sample is clipped when any |EMG| reaches this (raw units; the Myo's int8 rail).
    #[arg(long, default_value_t = 127.0, value_name = "COUNTS")]
    pub clip_level: f64,
    /// Consecutive clipped samples before the controller faults as saturated. Short clipping
    /// at contraction peaks is normal in real Myo data (0.1% of a pilot file's samples, in
    /// runs of up to 3 logger rows); a saturated or detached electrode stays on the rail.
    /// The default, 10, is 50 ms at 200 Hz.
    #[arg(long, default_value_t = 10, value_name = "N")]
    pub clip_consecutive: u32,
    /// Multiplies the FE model's output (units of its training force's 95th percentile) to
    /// give the controller's fraction of MVC. 1 takes that percentile as MVC.
    #[arg(long, default_value_t = 1.0, value_name = "FACTOR")]
    pub force_scale: f64,
    /// Stop after this many samples (`replay:` and `sim` only).
    #[arg(long, value_name = "N")]
    pub samples: Option<u64>,
    /// Source and sink queue capacity, samples, 1 to 1048576 (a full queue drops and counts
    /// for live sources; replay and sim at `--speed max` wait instead, losing nothing).
    #[arg(long, default_value_t = 1024, value_name = "N",
          value_parser = clap::value_parser!(u64).range(1..=MAX_QUEUE as u64))]
    pub queue: u64,
    /// Also accept UDP datagrams from this address or network (`192.168.1.20`,
    /// `10.0.0.0/24`; repeatable). By default only loopback senders count; datagrams from
    /// anyone else are counted and ignored.
    #[arg(long, value_name = "ADDR[/PREFIX]", value_parser = parse_net)]
    pub allow_from: Vec<IpNet>,
    /// Compute deadline per sample, ms (1 to 1000): a sample whose models and controller take
    /// longer latches an `overrun` fault with zero torque (detected by a separate monitor,
    /// so a stuck model is caught too).
    #[arg(long, default_value_t = 100, value_name = "MS",
          value_parser = clap::value_parser!(u64).range(1..=1000))]
    pub deadline_ms: u64,
    /// Serve a live web page of the run at this address (`--view` alone: 127.0.0.1:8787;
    /// `--view 127.0.0.1:0` picks a free port; the URL is printed on stderr): the EMG
    /// envelopes, the recognised gesture and vote share, the force estimate, the command,
    /// the state and any fault, 40 updates a second (server-sent events at /events). The
    /// engine never waits on it. Loopback addresses only, unless --view-any-address.
    #[arg(long, value_name = "ADDR", num_args = 0..=1,
          default_missing_value = super::view::DEFAULT_ADDR)]
    pub view: Option<String>,
    /// Allow a `--view` address other than loopback (anyone who reaches it sees the run).
    #[arg(long, requires = "view")]
    pub view_any_address: bool,
    #[command(flatten)]
    pub read: ReadArgs,
}

/// `--force`: `godirect:DEVICE`.
fn parse_force(s: &str) -> Result<PathBuf, String> {
    match s.strip_prefix("godirect:") {
        Some(p) if !p.is_empty() => Ok(PathBuf::from(p)),
        _ => Err(format!(
            "'{s}': expected godirect:DEVICE, a Go Direct dynamometer's hidraw node \
             (godirect:/dev/hidraw0)"
        )),
    }
}

/// `--allow-from`: a network `ADDR/PREFIX`, or one address.
fn parse_net(s: &str) -> Result<IpNet, String> {
    s.parse::<IpNet>()
        .or_else(|_| s.parse::<std::net::IpAddr>().map(IpNet::from))
        .map_err(|_| format!("'{s}': expected an IP address or network (10.0.0.0/24)"))
}

/// Parsed `--speed`: `None` = as fast as possible.
pub fn parse_speed(s: &str) -> Result<Option<f64>> {
    if s.eq_ignore_ascii_case("max") {
        return Ok(None);
    }
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(Some(v)),
        _ => bail!("--speed {s}: expected 1 (real time), a factor > 0, or max"),
    }
}

/// Loads a model file (streamed, see `wristemg_stream::load_model`) and checks its task.
pub fn load_model(path: &std::path::Path, task: Task) -> Result<Model> {
    let m = wristemg_stream::load_model(path)?;
    if m.task != task {
        bail!(
            "{} is a {} model, expected a {} model here",
            path.display(),
            m.task.name(),
            task.name()
        );
    }
    Ok(m)
}

/// A model slot of the engine.
pub type EngineModel = Option<Box<dyn SampleModel>>;

/// The models, wrapped for the engine, for a source at `rate_hz`.
pub fn chain_models(
    gr: Option<Model>,
    fe: Option<Model>,
    rate_hz: f64,
    force_scale: f64,
) -> Result<(EngineModel, EngineModel)> {
    let wrap = |m: Option<Model>| -> Result<EngineModel> {
        Ok(match m {
            Some(m) => Some(Box::new(
                ChainModel::new(m, rate_hz)?.with_force_scale(force_scale)?,
            )),
            None => None,
        })
    };
    Ok((wrap(gr)?, wrap(fe)?))
}

/// A source, its rate and (when known up front) its channel count.
struct BuiltSource {
    source: Box<dyn Source>,
    rate_hz: f64,
    channels: Option<usize>,
    what: String,
    /// An offline source at full speed: back-pressure instead of drops.
    lossless: bool,
    /// The unit of the samples' force, when the source has one (for `--lsl-out`).
    #[cfg_attr(not(feature = "lsl"), allow(dead_code))]
    force_unit: Option<String>,
}

fn build_source(
    args: &Args,
    channels: usize,
    unit: Option<wristemg_core::EmgUnit>,
) -> Result<BuiltSource> {
    let speed = parse_speed(&args.speed)?;
    if args.samples.is_some() && !args.source.is_offline() {
        bail!("--samples applies to replay: and sim sources only");
    }
    if args.force.is_some() && !matches!(args.source, SourceSpec::Myo(_)) {
        bail!(
            "--force applies to a myo: source only (the dynamometer's samples are put on the \
             armband's clock)"
        );
    }
    let rate = args.rate;
    let live_rate = || -> Result<f64> {
        if !(rate.is_finite() && rate > 0.0) {
            bail!("--rate {rate}: expected a rate > 0 Hz");
        }
        Ok(rate)
    };
    let stdin_source = |format: StreamFormat| -> Box<dyn Source> {
        Box::new(ReaderSource::new(
            std::io::BufReader::new(std::io::stdin()),
            format,
            "stdin",
            None,
        ))
    };
    Ok(match &args.source {
        SourceSpec::Replay(path) => {
            // Labels do not reach the engine; the recording is read as every command reads it.
            let rec = args.read.read_recording(
                path,
                &wristemg_pipeline::ChainConfig::reference().preprocess,
            )?;
            if let Some(u) = unit
                && rec.meta.emg_unit != u
            {
                bail!(
                    "{}: its EMG is in {}, the models were trained on {} (declare the unit of \
                     a generic CSV with --columns ...,unit=counts)",
                    path.display(),
                    rec.meta.emg_unit,
                    u
                );
            }
            let mut replay = ReplaySource::from_recording(&rec, speed)?;
            if let Some(n) = args.samples {
                let mut v = replay.samples().to_vec();
                v.truncate(usize::try_from(n).unwrap_or(usize::MAX));
                replay = ReplaySource::new(v, speed);
            }
            // At full speed a replay can take a while: a bar counts its samples (drawn only
            // on a terminal, never with --quiet), ticked from the source thread so the
            // engine never waits on it.
            let bar = super::progress::Bar::counting(args.quiet, "samples");
            let source: Box<dyn Source> = if speed.is_none() && bar.enabled() {
                let samples = replay.samples().to_vec();
                bar.begin("replay", samples.len() as u64);
                let mut it = samples.into_iter();
                let mut n = 0u64;
                Box::new(FnSource::new(
                    move || match it.next() {
                        Some(s) => {
                            n += 1;
                            if n % 256 == 0 {
                                bar.advance(256);
                            }
                            Some(s)
                        }
                        None => {
                            bar.finish();
                            None
                        }
                    },
                    None,
                ))
            } else {
                Box::new(replay)
            };
            BuiltSource {
                lossless: speed.is_none(),
                force_unit: rec.primary_force().map(|f| f.unit.clone()),
                source,
                rate_hz: rec.rate_hz,
                channels: Some(rec.channels()),
                what: format!(
                    "replay of {} ({} samples, {} channels, {} Hz)",
                    path.display(),
                    rec.len(),
                    rec.channels(),
                    rec.rate_hz
                ),
            }
        }
        SourceSpec::Sim(seed) => {
            let seed = *seed;
            let cfg = wristemg_sim::SimConfig {
                subjects: 1,
                seed,
                ..wristemg_sim::SimConfig::default()
            };
            let mut live = wristemg_sim::LiveSim::session(&cfg, 0, Hand::Right)?;
            let rate = live.rate_hz();
            let mut left = args.samples;
            let next = move || {
                if let Some(n) = left.as_mut() {
                    if *n == 0 {
                        return None;
                    }
                    *n -= 1;
                }
                let f = live.next_frame()?;
                Sample::new(f.time_s, f.index, &f.emg, Some(f.force_n)).ok()
            };
            BuiltSource {
                lossless: speed.is_none(),
                force_unit: Some("N".into()),
                source: Box::new(FnSource::new(next, speed)),
                rate_hz: rate,
                channels: Some(wristemg_sim::CHANNELS),
                what: format!("simulator (seed {seed}, subject S01, right forearm, {rate} Hz)"),
            }
        }
        SourceSpec::StdinCsv => {
            let rate = live_rate()?;
            BuiltSource {
                lossless: false,
                force_unit: None,
                source: stdin_source(StreamFormat::Csv { channels }),
                rate_hz: rate,
                channels: None,
                what: format!("CSV lines on stdin ({channels} channels, {rate} Hz)"),
            }
        }
        SourceSpec::StdinBinary => {
            let rate = live_rate()?;
            BuiltSource {
                lossless: false,
                force_unit: None,
                source: stdin_source(StreamFormat::Binary),
                rate_hz: rate,
                channels: None,
                what: format!("binary frames on stdin ({rate} Hz)"),
            }
        }
        SourceSpec::Myo(ports) => {
            let mut myo = super::myo_source::MyoSource::connect(ports)?;
            if let Some(dev) = &args.force {
                let clock = myo.clock();
                let f =
                    super::force_source::ForceInput::godirect(dev, args.force_period_ms, clock)?;
                myo = myo.with_force(f);
            }
            BuiltSource {
                lossless: false,
                force_unit: args.force.as_ref().map(|_| "N".to_string()),
                what: format!("Myo Armband: {}", myo.describe()),
                source: Box::new(myo),
                rate_hz: wristemg_acquire::MYO_EMG_RATE_HZ,
                channels: Some(wristemg_acquire::MYO_CHANNELS),
            }
        }
        SourceSpec::Lsl(stream) => lsl_source(stream, args.lsl_timeout)?,
        SourceSpec::Udp(addr) => {
            let rate = live_rate()?;
            let udp = UdpSource::bind(addr, None)?.allow(args.allow_from.iter().copied());
            let local = udp.local_addr()?;
            let senders = if args.allow_from.is_empty() {
                "loopback senders only".to_string()
            } else {
                format!(
                    "loopback and {}",
                    args.allow_from
                        .iter()
                        .map(|n| n.to_string())
                        .collect::<Vec<_>>()
                        .join(", ")
                )
            };
            BuiltSource {
                lossless: false,
                force_unit: None,
                source: Box::new(udp),
                rate_hz: rate,
                channels: None,
                what: format!("binary frames on udp {local}, {senders} ({rate} Hz)"),
            }
        }
    })
}

#[cfg(feature = "lsl")]
fn lsl_source(stream: &wristemg_stream::spec::LslStream, timeout_s: f64) -> Result<BuiltSource> {
    if !(timeout_s.is_finite() && (0.1..=3600.0).contains(&timeout_s)) {
        bail!("--lsl-timeout {timeout_s}: expected 0.1..=3600 s");
    }
    let (source, rate_hz, channels, what) = super::lsl::source(stream, timeout_s)?;
    Ok(BuiltSource {
        source,
        rate_hz,
        channels: Some(channels),
        what,
        lossless: false,
        force_unit: None,
    })
}

#[cfg(not(feature = "lsl"))]
fn lsl_source(_: &wristemg_stream::spec::LslStream, _: f64) -> Result<BuiltSource> {
    bail!("--source lsl:...: {}", super::lsl::NO_LSL)
}

/// `--lsl-out`: the source, tapped by the outlets (feature `lsl`), and what prints their
/// counts at the end.
#[cfg(feature = "lsl")]
fn with_outlets(
    args: &Args,
    spec: BuiltSource,
    model_channels: usize,
    unit: Option<wristemg_core::EmgUnit>,
) -> Result<(Box<dyn Source>, Option<super::lsl::OutletCounts>)> {
    let Some(name) = &args.lsl_out else {
        return Ok((spec.source, None));
    };
    let unit = match unit {
        Some(wristemg_core::EmgUnit::MyoCounts) => "counts".to_string(),
        Some(u) => u.to_string(),
        None => "unknown".to_string(),
    };
    let (tap, counts) = super::lsl::RunOutlets::open(
        name,
        spec.channels.unwrap_or(model_channels),
        spec.rate_hz,
        &unit,
        spec.force_unit.as_deref(),
        &spec.what,
    )?;
    eprintln!(
        "wristemg run: LSL outlet '{name}' (type EMG){}",
        if spec.force_unit.is_some() {
            format!(" and '{name}-force' (type Force)")
        } else {
            String::new()
        }
    );
    Ok((
        Box::new(TappedSource::new(spec.source, Box::new(tap))),
        Some(counts),
    ))
}

fn build_sinks(specs: &[SinkSpec]) -> Result<Vec<Box<dyn RecordSink>>> {
    let default = [SinkSpec::Stdout];
    let specs = if specs.is_empty() {
        &default[..]
    } else {
        specs
    };
    specs
        .iter()
        .map(|s| -> Result<Box<dyn RecordSink>> {
            Ok(match s {
                SinkSpec::Stdout => Box::new(JsonLinesSink::new(std::io::stdout())),
                SinkSpec::Csv(file) => Box::new(CsvSink::create(file)?),
                SinkSpec::Udp(addr) => Box::new(UdpSink::connect(addr)?),
            })
        })
        .collect()
}

/// The controller configuration: the file's, or the defaults at the source's rate.
fn controller_config(args: &Args, rate_hz: f64) -> Result<ControllerConfig> {
    match &args.config {
        Some(p) => {
            let c = ControllerConfig::load(p)?;
            if (c.sample_rate_hz - rate_hz).abs() > 0.05 * rate_hz {
                eprintln!(
                    "wristemg run: warning: {} sets sample_rate_hz = {} but the source runs at \
                     {rate_hz} Hz; slew limits will be off by that ratio",
                    p.display(),
                    c.sample_rate_hz
                );
            }
            Ok(c)
        }
        None => Ok(ControllerConfig {
            sample_rate_hz: rate_hz,
            ..ControllerConfig::default()
        }),
    }
}

/// Which model each `--calibration` file belongs to (see the flag's help), then applies each
/// and says which file went to which model. Every file is loaded and every assignment
/// decided before any model changes, so a refusal leaves nothing half applied.
fn apply_calibrations(
    paths: &[PathBuf],
    gr: &mut Option<Model>,
    fe: &mut Option<Model>,
) -> Result<()> {
    use wristemg_chain::calibration::Calibration;
    if paths.is_empty() {
        return Ok(());
    }
    if paths.len() > 2 {
        let names: Vec<String> = paths.iter().map(|p| p.display().to_string()).collect();
        bail!(
            "{} --calibration files ({}): at most one per model (2: one for --gr-model, one \
             for --fe-model)",
            paths.len(),
            names.join(", ")
        );
    }
    let mut files = Vec::with_capacity(paths.len());
    for p in paths {
        let (cal, sha) = Calibration::load(p).map_err(anyhow::Error::msg)?;
        files.push((p.display().to_string(), cal, sha));
    }
    let mut models: Vec<&mut Model> = gr.iter_mut().chain(fe.iter_mut()).collect();
    // The checksums of the models as given, before any calibration changes them.
    let sums: Vec<String> = models.iter().map(|m| m.checksum().to_string()).collect();
    let mut owner: Vec<Option<usize>> = vec![None; models.len()];
    // Files that name a model: to that model.
    for (i, (file, cal, sha)) in files.iter().enumerate() {
        let Some((field, sum)) = cal.model_named() else {
            continue;
        };
        let Some(j) = sums.iter().position(|s| *s == sum) else {
            // Why each given model refuses it (the messages of a single file).
            let why: Vec<String> = models
                .iter()
                .map(|m| {
                    let mut m = (**m).clone();
                    match cal.apply(&mut m, file, sha) {
                        Ok(()) => format!("the {} model: checksum {}", m.task.name(), m.checksum()),
                        Err(e) => format!("the {} model: {e}", m.task.name()),
                    }
                })
                .collect();
            bail!(
                "calibration {file} fits no given model: field '{field}' names the model with \
                 checksum {sum}; {}",
                why.join("; ")
            );
        };
        if let Some(k) = owner[j] {
            bail!(
                "calibrations {} and {file} are both for the {} model (checksum {sum}): give \
                 one --calibration per model",
                files[k].0,
                models[j].task.name()
            );
        }
        owner[j] = Some(i);
    }
    // A file of constants only: to every model no other file calibrates.
    for (i, (file, cal, _)) in files.iter().enumerate() {
        if cal.model_named().is_some() {
            continue;
        }
        let free: Vec<usize> = (0..models.len()).filter(|&j| owner[j].is_none()).collect();
        if free.is_empty() {
            let taken: Vec<String> = owner
                .iter()
                .zip(&models)
                .filter_map(|(o, m)| {
                    o.map(|k| format!("{} calibrates the {} model", files[k].0, m.task.name()))
                })
                .collect();
            bail!(
                "calibration {file} holds normalisation constants only (no model checksum), so \
                 it would apply to every given model, but {}: which model it is for is \
                 ambiguous; give one --calibration per model",
                taken.join(" and ")
            );
        }
        for j in free {
            owner[j] = Some(i);
        }
    }
    // The log is printed once every file applied, so a refusal says nothing was applied.
    let mut log = Vec::new();
    for (j, m) in models.iter_mut().enumerate() {
        let task = m.task.name();
        let Some(i) = owner[j] else {
            log.push(format!(
                "wristemg run: no calibration file is for the {task} model (checksum {}): it \
                 runs with its trained constants",
                &sums[j][..12]
            ));
            continue;
        };
        let (file, cal, sha) = &files[i];
        cal.apply(m, file, sha).map_err(|e| {
            if e.contains(file.as_str()) {
                anyhow::anyhow!("the {task} model: {e}")
            } else {
                anyhow::anyhow!("the {task} model: calibration {file}: {e}")
            }
        })?;
        log.push(format!(
            "wristemg run: calibration {file} (sha256 {}, subject {}) applied to the {task} \
             model: constants {:?} (trained {:?})",
            &sha[..12],
            cal.subject,
            m.fitted.scales,
            m.calibration.as_ref().map(|c| &c.trained_scales)
        ));
        if let Some(c) = m
            .calibration
            .as_ref()
            .filter(|c| !c.trained_offsets.is_empty())
        {
            log.push(format!(
                "wristemg run: the {task} model's rest levels {:?} (trained {:?})",
                m.fitted.offsets, c.trained_offsets
            ));
        }
    }
    for l in log {
        eprintln!("{l}");
    }
    Ok(())
}

/// Runs the subcommand.
pub fn run(args: Args) -> Result<()> {
    #[cfg(not(feature = "lsl"))]
    {
        if matches!(args.source, SourceSpec::Lsl(_)) {
            bail!("--source {}: {}", args.source, super::lsl::NO_LSL);
        }
        if args.lsl_out.is_some() {
            bail!("--lsl-out: {}", super::lsl::NO_LSL);
        }
    }
    if args.gr_model.is_none() && args.fe_model.is_none() {
        bail!("give --gr-model, --fe-model or both");
    }
    let gr = args
        .gr_model
        .as_deref()
        .map(|p| load_model(p, Task::Gr))
        .transpose()?;
    let fe = args
        .fe_model
        .as_deref()
        .map(|p| load_model(p, Task::Fe))
        .transpose()?;
    let (mut gr, mut fe) = (gr, fe);
    apply_calibrations(&args.calibration, &mut gr, &mut fe)?;
    let model_channels = gr.as_ref().or(fe.as_ref()).map_or(0, |m| m.input_channels);
    if let (Some(g), Some(f)) = (&gr, &fe)
        && g.input_channels != f.input_channels
    {
        bail!(
            "the GR model takes {} channels, the FE model {}: they cannot share a source",
            g.input_channels,
            f.input_channels
        );
    }
    let unit = gr.as_ref().or(fe.as_ref()).map(|m| m.emg_unit);
    if let (Some(g), Some(f)) = (&gr, &fe)
        && g.emg_unit != f.emg_unit
    {
        bail!(
            "the GR model was trained on EMG in {}, the FE model on {}: they cannot share a \
             source",
            g.emg_unit,
            f.emg_unit
        );
    }
    let spec = build_source(&args, model_channels, unit)?;
    if let Some(c) = spec.channels
        && c != model_channels
    {
        // The rule: a mismatch is a fault with zero torque, reported on the sink
        // (every sample carries it), not only a refusal to start. Say so up front as well.
        eprintln!(
            "wristemg run: warning: the source has {c} channels, the models take \
             {model_channels}: every sample will fault the controller (channel_mismatch)"
        );
    }
    // The device's range: |x| beyond the full scale of the models' EMG unit is impossible.
    let input_limit = unit.and_then(|u| u.full_scale());
    let (gr, fe) = chain_models(gr, fe, spec.rate_hz, args.force_scale)?;
    let ctl = Controller::new(controller_config(&args, spec.rate_hz)?)?;
    let ecfg = EngineConfig {
        channels: Some(model_channels),
        clip_level: args.clip_level,
        clip_consecutive: args.clip_consecutive,
        auto_enable: args.enable,
        input_limit,
        lossless: spec.lossless,
        safety: wristemg_stream::safety::SafetyConfig {
            deadline: std::time::Duration::from_millis(args.deadline_ms),
            ..Default::default()
        },
        ..EngineConfig::default()
    };
    let mut engine = Engine::new(ecfg, ctl, gr, fe)?;
    let view = match &args.view {
        Some(a) => {
            let addr = super::view::parse_addr(a, args.view_any_address)?;
            let slot = Arc::new(wristemg_stream::SnapshotSlot::new());
            engine.attach_view(slot.clone());
            let server = super::view::ViewServer::start(addr, slot)?;
            eprintln!("wristemg run: live view at http://{}/", server.addr());
            Some(server)
        }
        None => None,
    };
    let sinks = build_sinks(&args.sink)?;
    eprintln!("wristemg run: {}", spec.what);
    #[cfg(feature = "lsl")]
    let (source, outlets) = with_outlets(&args, spec, model_channels, unit)?;
    #[cfg(not(feature = "lsl"))]
    let source = spec.source; // --lsl-out was refused at the start

    let stop = Arc::new(AtomicBool::new(false));
    let queue = usize::try_from(args.queue).unwrap_or(MAX_QUEUE);
    let opts = RunOptions {
        input_capacity: queue,
        output_capacity: queue,
        enable: false,
    };
    let (report, _engine) = run_threads(engine, source, sinks, opts, stop)?;
    if let Some(v) = view {
        v.finish();
    }
    print_report(&report);
    #[cfg(feature = "lsl")]
    if let Some(c) = outlets {
        c.report("wristemg run");
    }
    let failure = outcome(&report, &args.sink);
    match failure {
        None => Ok(()),
        Some(f) => Err(f.into()),
    }
}

/// How `wristemg run` ended, when not cleanly: the message and the exit code (see the
/// README's safety contract).
#[derive(Debug)]
pub struct RunFailure {
    /// The process exit code.
    pub code: i32,
    /// What happened, for a person.
    pub message: String,
}

impl std::fmt::Display for RunFailure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.message)
    }
}

impl std::error::Error for RunFailure {}

/// Exit code: a fault was latched during the run (torque went to zero and stayed there).
pub const EXIT_FAULT: i32 = 3;
/// Exit code: the source failed or disconnected.
pub const EXIT_SOURCE: i32 = 4;
/// Exit code: a sink failed, closed or blocked.
pub const EXIT_SINK: i32 = 5;
/// Exit code: the engine missed its deadline and never came back, or failed (panicked).
pub const EXIT_HUNG: i32 = 6;

/// The most serious way the run went wrong, if any.
fn outcome(r: &RunReport, sinks: &[SinkSpec]) -> Option<RunFailure> {
    let sink_name = |i: usize| sinks.get(i).map_or("stdout".to_string(), |s| s.to_string());
    if r.stop == StopReason::EngineHung {
        return Some(RunFailure {
            code: EXIT_HUNG,
            message: format!(
                "the engine missed its compute deadline and did not recover; zero torque was \
                 sent to every sink after {} samples",
                r.samples
            ),
        });
    }
    if r.stop == StopReason::EngineFailed {
        return Some(RunFailure {
            code: EXIT_HUNG,
            message: format!(
                "the engine failed (panicked) after {} samples; zero torque was sent to every \
                 sink",
                r.samples
            ),
        });
    }
    let sink_err = r
        .sink_results
        .iter()
        .enumerate()
        .find_map(|(i, res)| res.as_ref().err().map(|e| (i, e.clone())));
    if r.stop == StopReason::SinkFailed || sink_err.is_some() {
        let what = match sink_err {
            Some((i, e)) => format!("sink {}: {e}", sink_name(i)),
            None => "a sink stopped accepting records".into(),
        };
        return Some(RunFailure {
            code: EXIT_SINK,
            message: format!("{what}; the controller was faulted (zero torque) and the run ended"),
        });
    }
    if r.stop == StopReason::Disconnected || r.source_error.is_some() {
        return Some(RunFailure {
            code: EXIT_SOURCE,
            message: format!(
                "the source failed{}; the controller was faulted (zero torque)",
                r.source_error
                    .as_ref()
                    .map(|e| format!(": {e}"))
                    .unwrap_or_default()
            ),
        });
    }
    if let Some(f) = r.final_state.fault().or(r.safety_fault) {
        return Some(RunFailure {
            code: EXIT_FAULT,
            message: format!(
                "a fault was latched during the run ({f}): torque went to zero and stayed there \
                 (see the records with state \"fault\")"
            ),
        });
    }
    None
}

fn print_report(r: &RunReport) {
    let l = &r.latency;
    eprintln!(
        "wristemg run: {} samples, stop: {:?}, final state: {}{}, latency p50 {:.1} µs, p99 \
         {:.1} µs, max {:.1} µs; source dropped {}, bad {}, rejected {}; sink drops {:?}; \
         timestamps: {} frozen, {} backwards, {} jumps, {} absurd, {} reordered, {} lost",
        r.samples,
        r.stop,
        r.final_state.name(),
        r.final_state
            .fault()
            .map(|f| format!(" ({f})"))
            .unwrap_or_default(),
        l.p50_us,
        l.p99_us,
        l.max_us,
        r.source.dropped,
        r.source.bad,
        r.source.rejected,
        r.sink_drops,
        r.time.frozen,
        r.time.backwards,
        r.time.jumps,
        r.time.absurd,
        r.time.reordered,
        r.time.lost
    );
}
