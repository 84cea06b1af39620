//! `wristemg record`: a guided, crash-safe recording session.
//!
//! The devices are opened here and handed to `wristemg_record::Session` as `Box<dyn Device>`:
//! the simulated armband(s) and dynamometer with `--simulate`, the Go Direct dynamometer on a
//! hidraw node with `--godirect`, and the Myo Armband through a BLED112 dongle with `--myo`
//! ([`open_myo`], the one place the Myo driver plugs in).

use anyhow::{Context, Result, bail};
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use wristemg_acquire::godirect::{GoDirect, GoDirectOptions, Hidraw};
use wristemg_acquire::myo::{MyoConfig, MyoDriver};
use wristemg_acquire::sim::emg::{Participant, SimEmg};
use wristemg_acquire::sim::godirect::SimGoDirect;
use wristemg_acquire::{AcqClock, Device};
use wristemg_core::Hand;
use wristemg_record::guide::{Guide, LineGuide, TerminalGuide};
use wristemg_record::{Protocol, Session, SessionConfig};

/// Which forearm(s) wear an armband.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Hands {
    /// The left forearm.
    Left,
    /// The right forearm.
    Right,
    /// Both, one armband each.
    Both,
}

impl Hands {
    fn list(self) -> Vec<Hand> {
        match self {
            Hands::Left => vec![Hand::Left],
            Hands::Right => vec![Hand::Right],
            Hands::Both => vec![Hand::Left, Hand::Right],
        }
    }
}

/// Arguments of `wristemg record`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The protocol: `paper` (five gestures with rest, hold, relax, then the 0-100 N
    /// step-force grip), `pilot` (MVC, static and dynamic tasks) or a TOML protocol file
    /// (format: crates/record/src/protocol.rs documentation and the README).
    #[arg(long, value_name = "paper|pilot|FILE")]
    pub protocol: String,
    /// Subject id (part of the file names: letters, digits, _ and -).
    #[arg(long, value_name = "ID")]
    pub subject: String,
    /// Forearm(s) wearing an armband.
    #[arg(long, value_enum)]
    pub hand: Hands,
    /// Output folder (created if missing). One `.wemg` file per task and forearm,
    /// `<subject>_<hand>_<task>.wemg`; an existing file is never overwritten (a `-2`, `-3`
    /// ... name is used and printed).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Use the simulators: a simulated participant following the cues, wearing simulated
    /// armbands, gripping a simulated Go Direct dynamometer (through the real driver).
    #[arg(long)]
    pub simulate: bool,
    /// With --simulate: session seconds per real second (e.g. 10 runs the protocol ten times
    /// faster).
    #[arg(long, value_name = "FACTOR", default_value_t = 1.0)]
    pub speed: f64,
    /// With --simulate: the same as --speed 20.
    #[arg(long)]
    pub fast: bool,
    /// The BLED112 dongle's serial port(s), one per armband, in the order of --hand (left
    /// first for `both`).
    #[arg(long, value_name = "PORT", num_args = 1..)]
    pub myo: Vec<String>,
    /// The Go Direct hand dynamometer's hidraw node (e.g. /dev/hidraw3).
    #[arg(long, value_name = "/dev/hidrawN")]
    pub godirect: Option<PathBuf>,
    /// Go Direct sampling period, ms (1..=1000).
    #[arg(long, value_name = "MS", default_value_t = 10)]
    pub period_ms: u32,
    /// Vibrate the armbands at each step's cue.
    #[arg(long)]
    pub vibrate: bool,
    /// Seed of the simulated signals.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Also publish what is recorded as Lab Streaming Layer streams, row by row as it is
    /// written: the EMG of each forearm (type EMG, int8 counts, 200 Hz) named NAME (default
    /// `wristemg-record`; NAME-left and NAME-right for both forearms) and, with a
    /// dynamometer, the force at those samples (type Force, N) named NAME-force. The
    /// timestamps are the session clock's (with --simulate --speed X they advance X times
    /// faster than LSL's clock). A queue that never holds the recorder up; drops are counted
    /// and printed at the end. Needs a build with `--features lsl`.
    #[arg(long, value_name = "NAME", num_args = 0..=1,
          default_missing_value = super::lsl::DEFAULT_RECORD_OUTLET,
          value_parser = super::lsl::parse_outlet_name)]
    pub lsl: Option<String>,
}

/// Opens a Myo Armband through a BLED112 dongle on `port`, worn on `hand`, stamping its
/// samples with the session's `clock`: scan for the first armband advertising the Myo
/// service, raw 200 Hz EMG, never sleep, reconnect on a lost link (the gap is marked).
pub fn open_myo(port: &str, hand: Hand, clock: AcqClock) -> Result<Box<dyn Device>> {
    let d = MyoDriver::open(port, MyoConfig::worn(hand, clock))
        .with_context(|| format!("--myo {port}: connecting to the Myo Armband ({hand} forearm)"))?;
    Ok(Box::new(d))
}

fn open_godirect(path: &Path, period_ms: u32, clock: AcqClock) -> Result<Box<dyn Device>> {
    let t = Hidraw::open(path)?;
    let mut d = GoDirect::open(t, clock, GoDirectOptions::default())
        .with_context(|| format!("opening the Go Direct dynamometer on {}", path.display()))?;
    d.set_period_us(period_ms * 1000)?;
    d.start()?;
    Ok(Box::new(d))
}

/// Runs the subcommand.
pub fn run(args: Args) -> Result<()> {
    #[cfg(not(feature = "lsl"))]
    if args.lsl.is_some() {
        bail!("--lsl: {}", super::lsl::NO_LSL);
    }
    let protocol = Protocol::resolve(&args.protocol)?;
    if !(1..=1000).contains(&args.period_ms) {
        bail!("--period-ms {}: expected 1..=1000 ms", args.period_ms);
    }
    let speed = if args.fast { 20.0 } else { args.speed };
    if !(speed.is_finite() && (0.1..=1000.0).contains(&speed)) {
        bail!("--speed {speed}: expected 0.1..=1000");
    }
    if speed != 1.0 && !args.simulate {
        bail!("--speed and --fast only apply with --simulate (real devices run in real time)");
    }
    let hands = args.hand.list();
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating the output folder {}", args.out.display()))?;
    let clock = AcqClock::scaled(speed);
    let participant = Participant::new();
    let mut emg: Vec<Box<dyn Device>> = Vec::new();
    let mut force: Option<Box<dyn Device>> = None;
    if args.simulate {
        if !args.myo.is_empty() || args.godirect.is_some() {
            bail!("--simulate replaces the devices: leave out --myo and --godirect");
        }
        for (i, &h) in hands.iter().enumerate() {
            emg.push(Box::new(SimEmg::new(
                clock,
                h,
                participant.clone(),
                args.seed.wrapping_add(i as u64),
            )));
        }
        let p = participant.clone();
        let sim = SimGoDirect::with_force(clock, Box::new(move |t| p.force_at(t)));
        let mut d = GoDirect::open(sim, clock, GoDirectOptions::default())?;
        d.set_period_us(args.period_ms * 1000)?;
        d.start()?;
        force = Some(Box::new(d));
    } else {
        if args.myo.is_empty() {
            bail!("no EMG source: give --myo PORT (one per forearm of --hand) or --simulate");
        }
        if args.myo.len() != hands.len() {
            bail!(
                "--hand {:?} needs {} --myo port(s), {} given",
                args.hand,
                hands.len(),
                args.myo.len()
            );
        }
        if let Some(p) = &args.godirect {
            force = Some(open_godirect(p, args.period_ms, clock)?);
        }
        for (port, &h) in args.myo.iter().zip(&hands) {
            emg.push(open_myo(port, h, clock)?);
        }
    }
    let mut cfg = SessionConfig::new(&args.subject, protocol, &args.out);
    cfg.vibrate = args.vibrate;
    let has_force = force.is_some();
    let mut session = Session::new(cfg, clock, emg, force)?;
    if args.simulate {
        session = session.with_participant(participant);
    }
    #[cfg(feature = "lsl")]
    let outlets = match &args.lsl {
        Some(name) => {
            let (tap, counts) =
                super::lsl::RecordOutlets::open(name, &args.subject, &hands, has_force)?;
            session = session.with_tap(Box::new(tap));
            eprintln!(
                "wristemg record: LSL outlet(s) '{name}'{}",
                if has_force {
                    format!(" and '{name}-force'")
                } else {
                    String::new()
                }
            );
            Some(counts)
        }
        None => None,
    };
    #[cfg(not(feature = "lsl"))]
    let _ = has_force;
    let stdout = std::io::stdout();
    let mut guide: Box<dyn Guide> = if stdout.is_terminal() {
        Box::new(TerminalGuide::new(stdout.lock()))
    } else {
        Box::new(LineGuide::new(stdout.lock()))
    };
    let result = session.run(guide.as_mut());
    // The session (and with it the outlets' tap) is gone: their counts are final.
    #[cfg(feature = "lsl")]
    if let Some(c) = outlets {
        c.report("wristemg record");
    }
    let written = result?;
    let rows: usize = written.iter().map(|w| w.rows).sum();
    guide.note(&format!(
        "done: {} files, {rows} samples in {}",
        written.len(),
        args.out.display()
    ));
    Ok(())
}
