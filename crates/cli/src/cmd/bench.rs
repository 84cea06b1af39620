//! `wristemg bench latency`: per-sample compute of the whole real-time chain; `wristemg bench
//! soak`: hours of streaming through the threaded engine, accelerated, checked against the
//! offline chain.
//!
//! Replays a recording through [`Engine::process_sample`] on this thread (no queues, no
//! threads, no I/O), so the figures are the chain's own cost: the checks, both models'
//! features, PCA and KNN / tree, and the controller. The first pass is a warm-up that is not
//! counted (caches, branch predictors, page faults of the model's buffers).

use super::read_args::ReadArgs;
use super::run::{chain_models, load_model};
use anyhow::{Context, Result, bail};
use std::path::PathBuf;
use wristemg_control::{Controller, ControllerConfig};
use wristemg_core::{Hand, Recording};
use wristemg_learn::KnnAlgorithm;
use wristemg_pipeline::{Model, ModelHead, Task};
use wristemg_stream::{Engine, EngineConfig, LatencyStats, Sample};

/// Arguments of `wristemg bench`.
#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(subcommand)]
    pub what: What,
}

/// The benchmarks.
#[derive(clap::Subcommand, Debug)]
pub enum What {
    /// p50, p99 and max of the per-sample compute (µs) over a replayed recording.
    Latency(LatencyArgs),
    /// Hours of simulated 200 Hz streaming through the threaded engine at full speed
    /// (monitor, queues, sinks): memory growth, missed deadlines, faults, and whether every
    /// model output equals the offline chain's.
    Soak(SoakArgs),
}

/// Arguments of `wristemg bench soak`.
#[derive(clap::Args, Debug)]
pub struct SoakArgs {
    /// Stream length in hours of the simulator's 200 Hz (0.001 to 48).
    #[arg(long, default_value_t = 8.0, value_name = "H")]
    pub hours: f64,
    /// How many channels the simulated-subject models use (mRMR top N of 8, 1 to 8).
    #[arg(long, default_value_t = 3, value_name = "N",
          value_parser = clap::value_parser!(u64).range(1..=8))]
    pub channels: u64,
    /// Seed of the simulated subject (models) and of the stream (seed + 1).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Compute deadline per sample, ms (as `wristemg run --deadline-ms`).
    #[arg(long, default_value_t = 100, value_name = "MS",
          value_parser = clap::value_parser!(u64).range(1..=1000))]
    pub deadline_ms: u64,
}

/// Arguments of `wristemg bench latency`.
#[derive(clap::Args, Debug)]
pub struct LatencyArgs {
    /// The GR model. With neither model given, both are trained first on a simulated subject
    /// (see --channels).
    #[arg(long, value_name = "MODEL")]
    pub gr_model: Option<PathBuf>,
    /// The FE model.
    #[arg(long, value_name = "MODEL")]
    pub fe_model: Option<PathBuf>,
    /// The recording to replay (any format wristemg reads). Default: the simulator's six
    /// protocol recordings of one subject's right forearm, back to back (200 Hz, 8 channels).
    #[arg(long, value_name = "FILE")]
    pub recording: Option<PathBuf>,
    /// Timed passes over the recording (after one warm-up pass).
    #[arg(long, default_value_t = 3)]
    pub repeat: usize,
    /// Without models: how many channels the simulated-subject models use (mRMR top N of 8).
    #[arg(long, default_value_t = 3, value_name = "N")]
    pub channels: usize,
    /// Seed of the simulated subject and recordings.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// The controller's watchdog, ms (as `watchdog_ms` in the controller file). Raise it to
    /// count instructions under valgrind or qemu, where a sample can take longer than 100 ms.
    #[arg(long, default_value_t = 100.0, value_name = "MS")]
    pub watchdog_ms: f64,
    #[command(flatten)]
    pub read: ReadArgs,
}

/// Runs the subcommand.
pub fn run(args: Args) -> Result<()> {
    match args.what {
        What::Latency(a) => latency(a),
        What::Soak(a) => soak(a),
    }
}

fn describe(m: &Model) -> String {
    let f = &m.fitted;
    let head = match &f.head {
        ModelHead::Gr { knn, .. } => format!(
            "KNN k={} over {} training points in {} dims ({})",
            knn.k(),
            knn.n_train(),
            knn.dims(),
            match knn.search_used() {
                KnnAlgorithm::KdTree => "kd-tree",
                KnnAlgorithm::Screen => "single-precision screen, exact distances",
                _ => "scan",
            }
        ),
        ModelHead::Fe { .. } => "regression tree".into(),
        ModelHead::Ridge { ridge } => format!(
            "ridge regression of degree {} in {} dims",
            ridge.degree(),
            ridge.dims()
        ),
        ModelHead::Lda { lda } => format!(
            "LDA over {} classes in {} dims",
            lda.classes().len(),
            lda.dims()
        ),
    };
    format!(
        "{}: channels {:?} of {}, {} features, {} PCA components, {head}",
        m.task.name(),
        f.channels.iter().map(|c| c + 1).collect::<Vec<_>>(),
        m.input_channels,
        f.standardiser.dims(),
        f.pca.n_components(),
    )
}

/// Samples of recordings played back to back on one continuous clock.
fn samples_of(recs: &[Recording]) -> Result<(Vec<Sample>, f64)> {
    let rate = recs[0].rate_hz;
    let mut out = Vec::new();
    for r in recs {
        if r.channels() != recs[0].channels() || r.rate_hz != rate {
            bail!("the replayed recordings differ in channels or rate");
        }
        for row in r.emg.rows() {
            let i = out.len();
            out.push(Sample::new(i as f64 / rate, i as u64, row, None)?);
        }
    }
    Ok((out, rate))
}

/// Peak and current resident memory, kB (Linux `/proc/self/status`).
pub fn memory_kb() -> Option<(u64, u64)> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let get = |key: &str| {
        s.lines()
            .find(|l| l.starts_with(key))?
            .split_whitespace()
            .nth(1)?
            .parse::<u64>()
            .ok()
    };
    Some((get("VmHWM:")?, get("VmRSS:")?))
}

fn latency(args: LatencyArgs) -> Result<()> {
    if args.repeat == 0 {
        bail!("--repeat 0: expected at least one timed pass");
    }
    if !(args.watchdog_ms.is_finite() && args.watchdog_ms > 0.0) {
        bail!(
            "--watchdog-ms {}: expected a period > 0 ms",
            args.watchdog_ms
        );
    }
    let (gr, fe, sim_recs) = if args.gr_model.is_none() && args.fe_model.is_none() {
        if !(1..=8).contains(&args.channels) {
            bail!("--channels {}: expected 1..=8", args.channels);
        }
        eprintln!(
            "bench latency: no model given; training GR and FE models (mRMR top {}) on a \
             simulated subject (seed {})",
            args.channels, args.seed
        );
        let (g, f, recs) = wristemg_pipeline::sim_models(args.channels, args.seed)?;
        (Some(g), Some(f), Some(recs))
    } else {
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
        (gr, fe, None)
    };
    let recs: Vec<Recording> = match (&args.recording, sim_recs) {
        (Some(p), _) => vec![
            args.read
                .read_recording(p, &wristemg_pipeline::ChainConfig::reference().preprocess)?,
        ],
        (None, Some(r)) => r,
        (None, None) => {
            let cfg = wristemg_sim::SimConfig {
                subjects: 1,
                seed: args.seed.wrapping_add(1),
                ..wristemg_sim::SimConfig::default()
            };
            wristemg_sim::Task::PROTOCOL
                .iter()
                .map(|&t| wristemg_sim::simulate_recording(&cfg, 0, Hand::Right, t))
                .collect::<Result<_, _>>()?
        }
    };
    let what = match &args.recording {
        Some(p) => p.display().to_string(),
        None => "simulated protocol, right forearm".into(),
    };
    let (samples, rate) = samples_of(&recs)?;
    for m in gr.iter().chain(fe.iter()) {
        if m.input_channels != recs[0].channels() {
            bail!(
                "the {} model takes {} channels, the recording has {}",
                m.task.name(),
                m.input_channels,
                recs[0].channels()
            );
        }
        outln!("model {}", describe(m));
    }
    let factor = gr
        .as_ref()
        .or(fe.as_ref())
        .map_or(1, |m| decimation(rate, m.config.preprocess.target_rate_hz));
    let (gr_m, fe_m) = chain_models(gr, fe, rate, 1.0)?;
    let ctl = Controller::new(ControllerConfig {
        sample_rate_hz: rate,
        watchdog_ms: args.watchdog_ms,
        ..ControllerConfig::default()
    })?;
    // No clipping faults: a faulted controller skips its torque path and would flatter the
    // figures. The check itself still runs on every sample.
    let ecfg = EngineConfig {
        clip_level: f64::INFINITY,
        ..EngineConfig::default()
    };
    let mut engine = Engine::new(ecfg, ctl, gr_m, fe_m)?;
    engine.enable()?;
    let n = samples.len();
    let span = n as f64 / rate;
    let mut all = LatencyStats::default();
    let mut computed = LatencyStats::default();
    let mut active = 0u64;
    for pass in 0..=args.repeat {
        for (i, s) in samples.iter().enumerate() {
            let mut s = *s;
            // One continuous clock and sequence across passes keep the timestamp check quiet.
            s.t_s += pass as f64 * span;
            s.seq += (pass * n) as u64;
            let r = engine.process_sample(&s);
            if pass == 0 {
                continue;
            }
            all.record(r.latency_ns);
            if (pass * n + i) % factor == 0 {
                computed.record(r.latency_ns);
            }
            active += (r.command.torque_nm != 0.0) as u64;
        }
    }
    if engine.controller().state().fault().is_some() {
        bail!(
            "the controller faulted during the replay ({}): the figures would not be the \
             whole chain's",
            engine
                .controller()
                .state()
                .fault()
                .map_or("?", |f| f.name())
        );
    }
    outln!(
        "recording {what}: {n} samples at {rate} Hz, {} timed passes after 1 warm-up; \
         torque commanded on {:.0}% of samples",
        args.repeat,
        100.0 * active as f64 / (n * args.repeat) as f64
    );
    let line = |name: &str, h: &LatencyStats| {
        let s = h.summary();
        outln!(
            "{name:<26} samples {:>8}  p50 {:>7.2} µs  p99 {:>7.2} µs  max {:>8.2} µs  mean {:>7.2} µs",
            s.count,
            s.p50_us,
            s.p99_us,
            s.max_us,
            s.mean_us
        );
    };
    line("per sample (all)", &all);
    if factor > 1 {
        line(&format!("per computed sample (1/{factor})"), &computed);
    }
    if let Some((hwm, rss)) = memory_kb() {
        outln!(
            "memory: peak resident {:.1} MB, resident now {:.1} MB",
            hwm as f64 / 1024.0,
            rss as f64 / 1024.0
        );
    }
    Ok(())
}

/// The chain's down-sampling factor (as the pipeline computes it).
fn decimation(rate_hz: f64, target_hz: f64) -> usize {
    wristemg_pipeline::prepare::decimation_factor(rate_hz, target_hz)
}

/// A running digest of what the models gave per sample: the gesture, its vote share and the
/// force estimate, bit for bit. Both passes of the soak fold the same fields the same way.
#[derive(Debug, Default)]
struct Digest {
    hasher: std::hash::DefaultHasher,
    n: u64,
}

impl Digest {
    fn add(&mut self, gesture: Option<wristemg_core::Gesture>, share: f64, force: Option<f64>) {
        use std::hash::Hasher;
        self.hasher.write_u8(gesture.map_or(255, |g| g as u8));
        self.hasher.write_u64(share.to_bits());
        self.hasher.write_u64(force.map_or(u64::MAX, f64::to_bits));
        self.n += 1;
    }

    fn value(&self) -> (u64, u64) {
        use std::hash::Hasher;
        (self.hasher.finish(), self.n)
    }
}

/// The soak's sink: digests every sample record, notes the resident memory after the first
/// tenth of the stream, and counts torque-commanding records.
struct DigestSink {
    out: std::sync::Arc<std::sync::Mutex<(Digest, Option<u64>, u64)>>,
    tenth: u64,
    seen: u64,
}

impl wristemg_stream::sink::RecordSink for DigestSink {
    fn write(
        &mut self,
        r: &wristemg_stream::OutputRecord,
    ) -> Result<(), wristemg_stream::StreamError> {
        if r.event != wristemg_stream::Event::Sample {
            return Ok(());
        }
        let mut g = self
            .out
            .lock()
            .map_err(|_| wristemg_stream::StreamError::Panicked("soak sink"))?;
        g.0.add(r.gesture, r.vote_share, r.force_est);
        g.2 += u64::from(r.command.torque_nm != 0.0);
        self.seen += 1;
        if self.seen == self.tenth {
            g.1 = memory_kb().map(|(_, rss)| rss);
        }
        Ok(())
    }
}

fn soak(args: SoakArgs) -> Result<()> {
    use std::sync::atomic::AtomicBool;
    use std::sync::{Arc, Mutex};
    if !(args.hours.is_finite() && (0.001..=48.0).contains(&args.hours)) {
        bail!("--hours {}: expected 0.001 to 48", args.hours);
    }
    let channels = args.channels as usize;
    eprintln!(
        "bench soak: training GR and FE models (mRMR top {channels}) on a simulated subject \
         (seed {})",
        args.seed
    );
    let (gr, fe, _) = wristemg_pipeline::sim_models(channels, args.seed)?;
    let cfg = wristemg_sim::SimConfig {
        subjects: 1,
        seed: args.seed.wrapping_add(1),
        ..wristemg_sim::SimConfig::default()
    };
    let rate = wristemg_sim::LiveSim::session(&cfg, 0, Hand::Right)?.rate_hz();
    let n = (args.hours * 3600.0 * rate).round() as u64;
    let stream = move || -> Result<Box<dyn FnMut() -> Option<Sample> + Send>> {
        let mut live = wristemg_sim::LiveSim::session(&cfg, 0, Hand::Right)?;
        let mut left = n;
        Ok(Box::new(move || {
            if left == 0 {
                return None;
            }
            left -= 1;
            let f = live.next_frame()?;
            Sample::new(f.time_s, f.index, &f.emg, Some(f.force_n)).ok()
        }))
    };

    // Pass 1: the offline chain, on this thread, no engine.
    let t0 = std::time::Instant::now();
    let (mut g1, mut f1) = chain_models(Some(gr.clone()), Some(fe.clone()), rate, 1.0)?;
    let (g1, f1) = (
        g1.as_mut().context("GR model")?,
        f1.as_mut().context("FE model")?,
    );
    let mut offline = Digest::default();
    let mut next = stream()?;
    let (mut ge, mut fe_est) = (
        wristemg_stream::ModelOutput::default(),
        wristemg_stream::ModelOutput::default(),
    );
    while let Some(s) = next() {
        g1.process(s.emg(), &mut ge);
        f1.process(s.emg(), &mut fe_est);
        let gr_ready = ge.ready.then_some(ge);
        let fe_ready = fe_est.ready.then_some(fe_est);
        offline.add(
            gr_ready.and_then(|e| e.gesture),
            gr_ready.map_or(0.0, |e| e.vote_share),
            fe_ready.and_then(|e| e.force),
        );
    }
    let t_offline = t0.elapsed();

    // Pass 2: the threaded engine at full speed (lossless), the monitor watching.
    let (gr_m, fe_m) = chain_models(Some(gr), Some(fe), rate, 1.0)?;
    let ctl = Controller::new(ControllerConfig {
        sample_rate_hz: rate,
        ..ControllerConfig::default()
    })?;
    let ecfg = EngineConfig {
        clip_consecutive: 10,
        auto_enable: true,
        input_limit: Some(128.0),
        lossless: true,
        safety: wristemg_stream::safety::SafetyConfig {
            deadline: std::time::Duration::from_millis(args.deadline_ms),
            ..Default::default()
        },
        ..EngineConfig::default()
    };
    let engine = Engine::new(ecfg, ctl, gr_m, fe_m)?;
    let out = Arc::new(Mutex::new((Digest::default(), None, 0u64)));
    let sink = DigestSink {
        out: out.clone(),
        tenth: (n / 10).max(1),
        seen: 0,
    };
    let before = memory_kb();
    let t1 = std::time::Instant::now();
    let (report, _) = wristemg_stream::run_threads(
        engine,
        Box::new(wristemg_stream::source::FnSource::new(stream()?, None)),
        vec![Box::new(sink)],
        wristemg_stream::RunOptions::default(),
        Arc::new(AtomicBool::new(false)),
    )?;
    let t_engine = t1.elapsed();
    let after = memory_kb();
    let g = out
        .lock()
        .map_err(|_| anyhow::anyhow!("soak sink poisoned"))?;
    let (online, rss_tenth, torque) = (&g.0, g.1, g.2);
    let same = online.value() == offline.value();
    let l = &report.latency;
    let over = l.max_us > args.deadline_ms as f64 * 1000.0;
    outln!(
        "soak: {:.2} h of {rate} Hz simulated streaming = {n} samples, {channels}-channel GR + FE \
         models, threaded engine at full speed",
        args.hours
    );
    outln!(
        "engine: {} samples in {:.1} s ({:.0}x real time); offline chain {:.1} s",
        report.samples,
        t_engine.as_secs_f64(),
        n as f64 / rate / t_engine.as_secs_f64().max(1e-9),
        t_offline.as_secs_f64()
    );
    outln!(
        "latency per sample: p50 {:.1} µs, p99 {:.1} µs, max {:.1} µs; deadline {} ms {}; \
         safety fault: {}; stop: {:?}; sink drops {:?}",
        l.p50_us,
        l.p99_us,
        l.max_us,
        args.deadline_ms,
        if over { "MISSED" } else { "never missed" },
        report
            .safety_fault
            .map_or("none".to_string(), |f| f.to_string()),
        report.stop,
        report.sink_drops
    );
    outln!(
        "torque commanded on {:.1}% of samples; model outputs vs offline chain: {} ({} records)",
        100.0 * torque as f64 / n.max(1) as f64,
        if same { "identical" } else { "DIFFERENT" },
        online.n
    );
    if let (Some((_, b)), Some(t), Some((hwm, a))) = (before, rss_tenth, after) {
        outln!(
            "memory: resident {:.1} MB before, {:.1} MB after 10% of the stream, {:.1} MB at \
             the end (growth over the last 90%: {:+.1} MB); peak {:.1} MB",
            b as f64 / 1024.0,
            t as f64 / 1024.0,
            a as f64 / 1024.0,
            (a as f64 - t as f64) / 1024.0,
            hwm as f64 / 1024.0
        );
    }
    if !same || report.safety_fault.is_some() || report.stop != wristemg_stream::StopReason::End {
        bail!(
            "soak failed: outputs {}, safety fault {:?}, stop {:?}",
            if same { "identical" } else { "different" },
            report.safety_fault,
            report.stop
        );
    }
    Ok(())
}
