//! The textual names of sources and sinks (`wristemg run --source SRC --sink SNK`), parsed
//! here so that every front end spells them the same way.
//!
//! | spec | meaning |
//! | --- | --- |
//! | `replay:FILE` | a recording file, replayed at its own timestamps |
//! | `stdin`, `stdin:csv` | CSV lines on standard input ([`crate::source::StreamFormat::Csv`]) |
//! | `stdin:binary` | binary frames on standard input (`PROTOCOL.md`) |
//! | `udp:PORT` | binary frames, one per datagram, bound on 127.0.0.1 |
//! | `udp:HOST:PORT` | the same, bound on `HOST` |
//! | `sim`, `sim:SEED` | the simulator, live (seed 1 by default) |
//! | `myo:PORT` | a Myo Armband through the BLED112 dongle on serial port `PORT` (e.g. `/dev/ttyACM0`), 200 Hz raw EMG |
//! | `myo:PORT@left,PORT2@right` | one armband per dongle, each tagged with its forearm (`left`/`right`); the first listed drives the engine, the others must stay connected |
//! | `lsl:NAME`, `lsl:name=NAME` | a Lab Streaming Layer stream found by its name (needs a build with the `lsl` feature) |
//! | `lsl:type=TYPE` | a Lab Streaming Layer stream found by its content type, e.g. `lsl:type=EMG` |
//!
//! Sinks: `stdout` (JSON lines), `csv:FILE`, `udp:HOST:PORT` (one JSON object per datagram).
//!
//! Building the source itself is the caller's business for `replay:`, `sim`, `myo:` and `lsl:`
//! (reading a recording, running the simulator or a serial port needs crates the real-time
//! side does not depend on).

use std::fmt;
use std::path::PathBuf;
use std::str::FromStr;
use wristemg_core::Hand;

/// Where samples come from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum SourceSpec {
    /// A recording file.
    Replay(PathBuf),
    /// CSV lines on standard input.
    StdinCsv,
    /// Binary frames on standard input.
    StdinBinary,
    /// Binary frames over UDP, bound on this address (`HOST:PORT`; a bare port was turned
    /// into `127.0.0.1:PORT`).
    Udp(String),
    /// The simulator with this seed.
    Sim(u64),
    /// Myo Armbands through their BLED112 dongles, one per port (1 or 2; the first drives
    /// the engine).
    Myo(Vec<MyoPort>),
    /// A Lab Streaming Layer stream (an inlet), found by name or by type.
    Lsl(LslStream),
}

/// Which Lab Streaming Layer stream a [`SourceSpec::Lsl`] (or anything else) looks for.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum LslStream {
    /// The stream whose `name` is this.
    Name(String),
    /// The first stream whose `type` (content type, e.g. `EMG`) is this.
    Type(String),
}

/// The longest stream name or type an `lsl:` spec takes, bytes.
pub const MAX_LSL_QUERY: usize = 200;

impl LslStream {
    /// Parses `NAME`, `name=NAME` or `type=TYPE` (what follows `lsl:`). The text must be
    /// 1..=[`MAX_LSL_QUERY`] bytes without quotes, NUL or control characters (it goes into
    /// LSL's query expression).
    pub fn parse(s: &str) -> Result<Self, String> {
        let (by_type, text) = if let Some(t) = s.strip_prefix("type=") {
            (true, t)
        } else if let Some(n) = s.strip_prefix("name=") {
            (false, n)
        } else {
            (false, s)
        };
        if text.is_empty() || text.len() > MAX_LSL_QUERY {
            return Err(format!(
                "a stream name or type of 1..={MAX_LSL_QUERY} bytes, got {}",
                text.len()
            ));
        }
        if let Some(c) = text
            .chars()
            .find(|&c| c == '\'' || c == '"' || c.is_control())
        {
            return Err(format!(
                "a stream name or type without quotes or control characters (found {c:?})"
            ));
        }
        Ok(if by_type {
            LslStream::Type(text.to_string())
        } else {
            LslStream::Name(text.to_string())
        })
    }

    /// LSL's query expression for it (XPath 1.0 over the stream info), e.g. `name='X'`.
    pub fn predicate(&self) -> String {
        match self {
            LslStream::Name(n) => format!("name='{n}'"),
            LslStream::Type(t) => format!("type='{t}'"),
        }
    }
}

impl fmt::Display for LslStream {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            LslStream::Name(n) => write!(f, "name={n}"),
            LslStream::Type(t) => write!(f, "type={t}"),
        }
    }
}

/// One armband of a [`SourceSpec::Myo`]: its dongle's serial port and its forearm.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MyoPort {
    /// The dongle's serial port (e.g. `/dev/ttyACM0`).
    pub port: String,
    /// The forearm ([`Hand::Unknown`] when not given).
    pub hand: Hand,
}

/// The most armbands a `myo:` spec lists (one per forearm).
pub const MAX_MYO_ARMBANDS: usize = 2;

fn parse_myo(s: &str, list: &str) -> Result<SourceSpec, SpecError> {
    let mut out: Vec<MyoPort> = Vec::new();
    for item in list.split(',') {
        let (port, hand) = match item.rsplit_once('@') {
            Some((p, h)) => match h.to_ascii_lowercase().as_str() {
                "left" => (p, Hand::Left),
                "right" => (p, Hand::Right),
                _ => return Err(err(s, MYO)),
            },
            None => (item, Hand::Unknown),
        };
        if port.is_empty() || out.iter().any(|m| m.port == port) {
            return Err(err(s, MYO));
        }
        out.push(MyoPort {
            port: port.to_string(),
            hand,
        });
    }
    // Two armbands: each names its forearm, and they differ.
    if out.len() > MAX_MYO_ARMBANDS
        || (out.len() > 1
            && (out.iter().any(|m| m.hand == Hand::Unknown) || out[0].hand == out[1].hand))
    {
        return Err(err(s, MYO));
    }
    Ok(SourceSpec::Myo(out))
}

/// A source or sink spec that does not parse.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("'{given}': expected {expected}")]
pub struct SpecError {
    /// What was given (at most 80 characters of it).
    pub given: String,
    /// What is accepted.
    pub expected: &'static str,
}

const SOURCES: &str = "replay:FILE, stdin, stdin:binary, udp:PORT, udp:HOST:PORT, sim, sim:SEED, \
                       myo:PORT, lsl:NAME or lsl:type=TYPE";
const LSL: &str = "lsl:NAME, lsl:name=NAME or lsl:type=TYPE (an LSL stream's name or content \
                   type, 1..=200 bytes without quotes or control characters)";
const MYO: &str = "myo:PORT, myo:PORT@left or myo:PORT@left,PORT2@right (one dongle port per \
                   armband, each with its forearm, left or right)";
const SINKS: &str = "stdout, csv:FILE or udp:HOST:PORT";

fn err(given: &str, expected: &'static str) -> SpecError {
    SpecError {
        given: crate::clip_text(given, 80),
        expected,
    }
}

impl FromStr for SourceSpec {
    type Err = SpecError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        if let Some(list) = s.strip_prefix("myo:") {
            return parse_myo(s, list);
        }
        if let Some(q) = s.strip_prefix("lsl:") {
            return LslStream::parse(q)
                .map(SourceSpec::Lsl)
                .map_err(|_| err(s, LSL));
        }
        if let Some(file) = s.strip_prefix("replay:") {
            if file.is_empty() {
                return Err(err(s, SOURCES));
            }
            return Ok(SourceSpec::Replay(PathBuf::from(file)));
        }
        if let Some(addr) = s.strip_prefix("udp:") {
            if addr.parse::<u16>().is_ok() {
                return Ok(SourceSpec::Udp(format!("127.0.0.1:{addr}")));
            }
            // HOST:PORT with a numeric port (IPv6 hosts in brackets).
            let ok = addr
                .rsplit_once(':')
                .is_some_and(|(h, p)| !h.is_empty() && p.parse::<u16>().is_ok());
            return if ok {
                Ok(SourceSpec::Udp(addr.to_string()))
            } else {
                Err(err(s, SOURCES))
            };
        }
        match s {
            "stdin" | "stdin:csv" => Ok(SourceSpec::StdinCsv),
            "stdin:binary" => Ok(SourceSpec::StdinBinary),
            "sim" => Ok(SourceSpec::Sim(1)),
            _ => match s.strip_prefix("sim:").map(str::parse::<u64>) {
                Some(Ok(seed)) => Ok(SourceSpec::Sim(seed)),
                _ => Err(err(s, SOURCES)),
            },
        }
    }
}

impl fmt::Display for SourceSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SourceSpec::Replay(p) => write!(f, "replay:{}", p.display()),
            SourceSpec::StdinCsv => f.write_str("stdin"),
            SourceSpec::StdinBinary => f.write_str("stdin:binary"),
            SourceSpec::Udp(a) => write!(f, "udp:{a}"),
            SourceSpec::Sim(seed) => write!(f, "sim:{seed}"),
            SourceSpec::Lsl(q) => write!(f, "lsl:{q}"),
            SourceSpec::Myo(ports) => {
                f.write_str("myo:")?;
                for (i, m) in ports.iter().enumerate() {
                    if i > 0 {
                        f.write_str(",")?;
                    }
                    f.write_str(&m.port)?;
                    if m.hand != Hand::Unknown {
                        write!(f, "@{}", m.hand)?;
                    }
                }
                Ok(())
            }
        }
    }
}

impl SourceSpec {
    /// True for the sources that are files or generators rather than live streams: they
    /// can be paced or run as fast as the engine takes them.
    pub fn is_offline(&self) -> bool {
        matches!(self, SourceSpec::Replay(_) | SourceSpec::Sim(_))
    }
}

/// Where records go.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum SinkSpec {
    /// JSON lines on standard output.
    Stdout,
    /// A CSV file (created or truncated).
    Csv(PathBuf),
    /// One JSON object per datagram to `HOST:PORT`.
    Udp(String),
}

impl FromStr for SinkSpec {
    type Err = SpecError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        if s == "stdout" {
            return Ok(SinkSpec::Stdout);
        }
        if let Some(file) = s.strip_prefix("csv:")
            && !file.is_empty()
        {
            return Ok(SinkSpec::Csv(PathBuf::from(file)));
        }
        if let Some(addr) = s.strip_prefix("udp:")
            && addr
                .rsplit_once(':')
                .is_some_and(|(h, p)| !h.is_empty() && p.parse::<u16>().is_ok())
        {
            return Ok(SinkSpec::Udp(addr.to_string()));
        }
        Err(err(s, SINKS))
    }
}

impl fmt::Display for SinkSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SinkSpec::Stdout => f.write_str("stdout"),
            SinkSpec::Csv(p) => write!(f, "csv:{}", p.display()),
            SinkSpec::Udp(a) => write!(f, "udp:{a}"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sources_parse_and_print_back() {
        let cases = [
            ("replay:a/b.csv", SourceSpec::Replay("a/b.csv".into())),
            ("stdin", SourceSpec::StdinCsv),
            ("stdin:csv", SourceSpec::StdinCsv),
            ("stdin:binary", SourceSpec::StdinBinary),
            ("udp:9000", SourceSpec::Udp("127.0.0.1:9000".into())),
            ("udp:0.0.0.0:9000", SourceSpec::Udp("0.0.0.0:9000".into())),
            ("udp:[::1]:9000", SourceSpec::Udp("[::1]:9000".into())),
            ("sim", SourceSpec::Sim(1)),
            ("sim:42", SourceSpec::Sim(42)),
        ];
        for (text, want) in cases {
            let got: SourceSpec = text.parse().unwrap();
            assert_eq!(got, want, "{text}");
            assert_eq!(got.to_string().parse::<SourceSpec>().unwrap(), want);
        }
        for bad in [
            "",
            "replay:",
            "udp:",
            "udp:x",
            "udp:host:99999",
            "sim:x",
            "file.csv",
        ] {
            let e = bad.parse::<SourceSpec>().unwrap_err();
            assert!(e.to_string().contains("expected replay:FILE"), "{bad}: {e}");
        }
        let long = "x".repeat(10_000);
        assert!(long.parse::<SourceSpec>().unwrap_err().to_string().len() < 300);
    }

    #[test]
    fn myo_sources_parse_and_print_back() {
        let one = |port: &str, hand| MyoPort {
            port: port.into(),
            hand,
        };
        let cases = [
            ("myo:/dev/ttyACM0", vec![one("/dev/ttyACM0", Hand::Unknown)]),
            (
                "myo:/dev/ttyACM0@left",
                vec![one("/dev/ttyACM0", Hand::Left)],
            ),
            (
                "myo:/dev/ttyACM0@left,/dev/ttyACM1@Right",
                vec![
                    one("/dev/ttyACM0", Hand::Left),
                    one("/dev/ttyACM1", Hand::Right),
                ],
            ),
        ];
        for (text, want) in cases {
            let got: SourceSpec = text.parse().unwrap();
            assert_eq!(got, SourceSpec::Myo(want.clone()), "{text}");
            assert_eq!(got.to_string().parse::<SourceSpec>().unwrap(), got);
            assert!(!got.is_offline());
        }
        for bad in [
            "myo:",
            "myo:@left",
            "myo:/dev/a@up",
            "myo:/dev/a,",
            "myo:/dev/a@left,/dev/a@right",
            "myo:/dev/a@left,/dev/b@left",
            "myo:/dev/a,/dev/b@right",
            "myo:/dev/a@left,/dev/b@right,/dev/c@left",
        ] {
            let e = bad.parse::<SourceSpec>().unwrap_err();
            assert!(
                e.to_string().contains("myo:PORT@left,PORT2@right"),
                "{bad}: {e}"
            );
        }
    }

    #[test]
    fn lsl_sources_parse_and_print_back() {
        let cases = [
            ("lsl:MyoEMG-right", LslStream::Name("MyoEMG-right".into())),
            ("lsl:name=wristemg", LslStream::Name("wristemg".into())),
            ("lsl:type=EMG", LslStream::Type("EMG".into())),
            ("lsl:a b=c", LslStream::Name("a b=c".into())),
        ];
        for (text, want) in cases {
            let got: SourceSpec = text.parse().unwrap();
            assert_eq!(got, SourceSpec::Lsl(want.clone()), "{text}");
            assert_eq!(got.to_string().parse::<SourceSpec>().unwrap(), got);
            assert!(!got.is_offline());
        }
        assert_eq!(LslStream::Type("EMG".into()).predicate(), "type='EMG'");
        assert_eq!(LslStream::Name("x y".into()).predicate(), "name='x y'");
        let long = format!("lsl:{}", "n".repeat(201));
        for bad in [
            "lsl:",
            "lsl:type=",
            "lsl:name=",
            "lsl:it's",
            "lsl:type=EMG' or name='x",
            "lsl:a\"b",
            "lsl:a\nb",
            long.as_str(),
        ] {
            let e = bad.parse::<SourceSpec>().unwrap_err();
            assert!(e.to_string().contains("lsl:type=TYPE"), "{bad}: {e}");
        }
    }

    #[test]
    fn sinks_parse_and_print_back() {
        for (text, want) in [
            ("stdout", SinkSpec::Stdout),
            ("csv:out.csv", SinkSpec::Csv("out.csv".into())),
            ("udp:127.0.0.1:9001", SinkSpec::Udp("127.0.0.1:9001".into())),
        ] {
            let got: SinkSpec = text.parse().unwrap();
            assert_eq!(got, want);
            assert_eq!(got.to_string().parse::<SinkSpec>().unwrap(), want);
        }
        for bad in ["", "csv:", "udp:9001", "file.csv", "stderr"] {
            assert!(bad.parse::<SinkSpec>().is_err(), "{bad}");
        }
    }
}
