//! What the participant sees: the step to do now, a countdown, the next step, and a level bar
//! per EMG channel. [`TerminalGuide`] redraws a few lines in place on a terminal;
//! [`LineGuide`] prints one line per step (for logs, pipes and tests).

use std::io::Write;
use wristemg_core::Hand;

/// The state shown to the participant.
#[derive(Debug, Clone)]
pub struct View {
    /// 1-based task number and the count.
    pub task: (usize, usize),
    /// Task name.
    pub task_name: String,
    /// 1-based step number in the task and the count.
    pub step: (usize, usize),
    /// What to do now.
    pub instruction: String,
    /// Step length, s.
    pub duration_s: f64,
    /// Time left in the step, s.
    pub remaining_s: f64,
    /// The next step's instruction (or the end).
    pub next: String,
    /// Session time at the step's start, s.
    pub started_s: f64,
    /// Mean |EMG| per channel over the last 0.2 s, per armband.
    pub levels: Vec<(Hand, [f64; 8])>,
    /// Latest grip force, N, with the step's target.
    pub force: Option<(f64, Option<f64>)>,
}

/// Something that shows the [`View`].
pub trait Guide {
    /// A new step started.
    fn step(&mut self, v: &View);
    /// Periodic refresh (about 10 per second).
    fn refresh(&mut self, v: &View);
    /// A message (a file written, a device event).
    fn note(&mut self, msg: &str);
}

/// One line per step, on any writer.
#[derive(Debug)]
pub struct LineGuide<W: Write> {
    out: W,
}

impl<W: Write> LineGuide<W> {
    /// Prints to `out`.
    pub fn new(out: W) -> Self {
        LineGuide { out }
    }
}

impl<W: Write> Guide for LineGuide<W> {
    fn step(&mut self, v: &View) {
        let force = match v.force {
            Some((_, Some(target))) => format!(" [target {target:.0} N]"),
            _ => String::new(),
        };
        let _ = writeln!(
            self.out,
            "[{:7.1} s] task {}/{} {}, step {}/{} ({:.1} s): {}{force}; next: {}",
            v.started_s,
            v.task.0,
            v.task.1,
            v.task_name,
            v.step.0,
            v.step.1,
            v.duration_s,
            v.instruction,
            v.next
        );
        let _ = self.out.flush();
    }
    fn refresh(&mut self, _v: &View) {}
    fn note(&mut self, msg: &str) {
        let _ = writeln!(self.out, "{msg}");
        let _ = self.out.flush();
    }
}

/// In-place redraw on a terminal (plain ANSI cursor movement).
#[derive(Debug)]
pub struct TerminalGuide<W: Write> {
    out: W,
    drawn: usize,
}

impl<W: Write> TerminalGuide<W> {
    /// Draws on `out`, which should be a terminal.
    pub fn new(out: W) -> Self {
        TerminalGuide { out, drawn: 0 }
    }
}

/// Full bar: 64 counts of mean |x| (a strong contraction, shared/data/README.md levels).
const BAR_FULL: f64 = 64.0;
const BAR_CHARS: usize = 20;

fn bar(level: f64) -> String {
    let n = ((level / BAR_FULL).clamp(0.0, 1.0) * BAR_CHARS as f64).round() as usize;
    format!("{}{}", "#".repeat(n), ".".repeat(BAR_CHARS - n))
}

impl<W: Write> Guide for TerminalGuide<W> {
    fn step(&mut self, v: &View) {
        self.refresh(v);
    }

    fn refresh(&mut self, v: &View) {
        let mut lines = vec![
            format!(
                "Task {}/{} {}   step {}/{}",
                v.task.0, v.task.1, v.task_name, v.step.0, v.step.1
            ),
            format!(
                ">> NOW: {}   {:4.1} s left",
                v.instruction,
                v.remaining_s.max(0.0)
            ),
            format!("   next: {}", v.next),
        ];
        if let Some((f, target)) = v.force {
            lines.push(match target {
                Some(t) => format!("   force {f:6.1} N   target {t:.0} N"),
                None => format!("   force {f:6.1} N"),
            });
        }
        for (hand, lv) in &v.levels {
            for (c, l) in lv.iter().enumerate() {
                lines.push(format!("   {hand:>5} ch{} |{}| {l:5.1}", c + 1, bar(*l)));
            }
        }
        let mut s = String::new();
        if self.drawn > 0 {
            s.push_str(&format!("\x1b[{}A", self.drawn));
        }
        for l in &lines {
            s.push_str("\x1b[2K");
            s.push_str(l);
            s.push('\n');
        }
        self.drawn = lines.len();
        let _ = self.out.write_all(s.as_bytes());
        let _ = self.out.flush();
    }

    fn note(&mut self, msg: &str) {
        let _ = writeln!(self.out, "{msg}");
        self.drawn = 0;
        let _ = self.out.flush();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn view() -> View {
        View {
            task: (1, 2),
            task_name: "grip".into(),
            step: (2, 3),
            instruction: "squeeze".into(),
            duration_s: 5.0,
            remaining_s: 3.25,
            next: "relax".into(),
            started_s: 1.0,
            levels: vec![(Hand::Right, [0.0, 32.0, 64.0, 200.0, 0.0, 0.0, 0.0, 0.0])],
            force: Some((39.5, Some(40.0))),
        }
    }

    #[test]
    fn the_terminal_view_redraws_in_place_with_a_bar_per_channel() {
        let mut out = Vec::new();
        let mut g = TerminalGuide::new(&mut out);
        g.refresh(&view());
        g.refresh(&view());
        let s = String::from_utf8(out).unwrap();
        // 4 text lines + 8 channel bars, then the second draw moves up over them.
        assert_eq!(s.matches('\n').count(), 24);
        assert_eq!(s.matches("\x1b[12A").count(), 1);
        assert!(s.contains(">> NOW: squeeze    3.2 s left"), "{s}");
        assert!(s.contains("right ch2 |##########..........|  32.0"), "{s}");
        assert!(s.contains("right ch4 |####################| 200.0"), "{s}");
        assert!(s.contains("force   39.5 N   target 40 N"), "{s}");
    }

    #[test]
    fn the_line_view_prints_one_line_per_step() {
        let mut out = Vec::new();
        let mut g = LineGuide::new(&mut out);
        g.step(&view());
        g.refresh(&view());
        let s = String::from_utf8(out).unwrap();
        assert_eq!(
            s,
            "[    1.0 s] task 1/2 grip, step 2/3 (5.0 s): squeeze [target 40 N]; next: relax\n"
        );
    }
}
