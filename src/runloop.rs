//! The loop every training run shares: the stage trainer ([`crate::train::trainer`]), A3C and
//! DQN ([`crate::agent`]) each describe one unit of their work (a training step, a round of
//! the A3C workers, a DQN episode) as a [`Work`], and [`drive`] runs units until the target,
//! with one progress bar, SIGINT / SIGTERM polled after every unit, and checkpoints every
//! `ckpt_every` units of progress, at the end and on an interrupt. A resumed run starts from
//! the position its checkpoint holds ([`Work::position`]) after [`same_run`] has checked that
//! it is the same run.
//!
//! It sits below `train` and `agent` (it knows neither), so that the agent needs nothing of the
//! stage trainer.

use anyhow::{bail, Result};
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// Set by SIGINT / SIGTERM (one handler for the process; every loop polls it).
pub fn interrupt_flag() -> Arc<AtomicBool> {
    static FLAG: std::sync::OnceLock<Arc<AtomicBool>> = std::sync::OnceLock::new();
    FLAG.get_or_init(|| {
        let f = Arc::new(AtomicBool::new(false));
        let g = f.clone();
        // a second handler cannot be installed (tests run several trainings): then Ctrl-C
        // keeps its default meaning
        let _ = ctrlc::set_handler(move || g.store(true, Ordering::SeqCst));
        f
    })
    .clone()
}

/// A progress bar over `n` items named `what` (`None` when progress is not shown): position,
/// a message, and the time left.
pub fn bar(n: u64, what: &str, show: bool) -> Option<indicatif::ProgressBar> {
    show.then(|| {
        let b = indicatif::ProgressBar::new(n);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{prefix} [{bar:30}] {pos}/{len} {msg} ETA {eta}",
            )
            .expect("a valid template")
            .progress_chars("=> "),
        );
        b.set_prefix(what.to_string());
        b
    })
}

/// Lines for the person watching: above the bar while it is shown, else nowhere (a run
/// without progress, e.g. under a test or in a log file, prints only its result).
pub struct Progress(Option<indicatif::ProgressBar>);

impl Progress {
    pub fn println(&self, line: String) {
        if let Some(b) = &self.0 {
            b.println(line);
        }
    }
}

/// How far a run goes and how often it checkpoints.
#[derive(Clone, Debug)]
pub struct Cadence {
    /// The bar's name (the stage, `a3c`, `dqn`).
    pub what: String,
    /// Units of progress at which the run ends (a resumed run continues to it).
    pub target: u64,
    /// Checkpoint whenever the position passes a multiple of this (at least 1).
    pub ckpt_every: u64,
    pub progress: bool,
}

/// One kind of run, stepped by [`drive`].
pub trait Work {
    /// Units of progress so far (steps, episodes), counting those of the run it resumed.
    fn position(&self) -> u64;
    /// One unit of work; the bar's new message.
    fn unit(&mut self, out: &Progress) -> Result<String>;
    /// Write everything a resumed run needs (and the weights as they are now).
    fn checkpoint(&mut self) -> Result<()>;
}

/// Run `work` to `c.target`; whether it stopped on an interrupt (after writing a checkpoint).
pub fn drive(work: &mut dyn Work, c: &Cadence) -> Result<bool> {
    let stop = interrupt_flag();
    let out = Progress(bar(c.target, &c.what, c.progress));
    if let Some(b) = &out.0 {
        b.set_position(work.position());
        b.reset_eta();
    }
    let every = c.ckpt_every.max(1);
    let mut interrupted = false;
    while work.position() < c.target {
        let before = work.position();
        let msg = work.unit(&out)?;
        let at = work.position();
        if let Some(b) = &out.0 {
            b.set_position(at);
            b.set_message(msg);
        }
        interrupted = stop.swap(false, Ordering::SeqCst);
        if at / every > before / every || at >= c.target || interrupted {
            work.checkpoint()?;
        }
        if interrupted {
            break;
        }
    }
    if let Some(b) = &out.0 {
        b.finish_and_clear();
    }
    Ok(interrupted)
}

/// Refuse to resume `path` as another run: `stored` and `given` are the (flag, value) pairs that
/// make a run (`--seed`, `--config`, ...), as the checkpoint holds them and as given now.
pub fn same_run(path: &Path, stored: &[(&str, String)], given: &[(&str, String)]) -> Result<()> {
    if stored == given {
        return Ok(());
    }
    let list = |v: &[(&str, String)]| {
        v.iter()
            .map(|(k, x)| format!("{k} {x}"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let flags: Vec<&str> = stored.iter().map(|p| p.0).collect();
    bail!(
        "{}: that run has {}, this one {}; resume it with the same {}",
        path.display(),
        list(stored),
        list(given),
        flags.join(", ")
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Counts units; checkpoints record the position they were written at.
    struct Count {
        at: u64,
        step: u64,
        ckpts: Vec<u64>,
    }

    impl Work for Count {
        fn position(&self) -> u64 {
            self.at
        }
        fn unit(&mut self, _: &Progress) -> Result<String> {
            self.at += self.step;
            Ok(String::new())
        }
        fn checkpoint(&mut self) -> Result<()> {
            self.ckpts.push(self.at);
            Ok(())
        }
    }

    #[test]
    fn checkpoints_fall_on_the_cadence_and_at_the_end() {
        let c = Cadence {
            what: "t".into(),
            target: 11,
            ckpt_every: 4,
            progress: false,
        };
        let mut w = Count {
            at: 0,
            step: 1,
            ckpts: vec![],
        };
        assert!(!drive(&mut w, &c).unwrap());
        assert_eq!(w.ckpts, vec![4, 8, 11]);
        // resumed at 5: the same multiples; units of 3 pass 8 between 6 and 9
        let mut w = Count {
            at: 5,
            step: 3,
            ckpts: vec![],
        };
        drive(&mut w, &c).unwrap();
        assert_eq!(w.ckpts, vec![8, 11]);
        // nothing to do
        let mut w = Count {
            at: 11,
            step: 1,
            ckpts: vec![],
        };
        drive(&mut w, &c).unwrap();
        assert!(w.ckpts.is_empty());
    }

    #[test]
    fn another_run_is_not_resumed() {
        let p = Path::new("x/state.json");
        let a = [
            ("--seed", "1".to_string()),
            ("--config", "tiny".to_string()),
        ];
        let b = [
            ("--seed", "2".to_string()),
            ("--config", "tiny".to_string()),
        ];
        assert!(same_run(p, &a, &a).is_ok());
        let e = same_run(p, &a, &b).unwrap_err().to_string();
        assert!(e.contains("--seed 1") && e.contains("--seed 2"), "{e}");
        assert!(
            e.contains("resume it with the same --seed, --config"),
            "{e}"
        );
    }
}
