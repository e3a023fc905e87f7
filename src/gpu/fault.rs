//! GPU faults: out-of-memory, validation and internal errors and device loss become one-line
//! errors of the next wait, read-back or dispatch, instead of wgpu's default panic (an abort of
//! the whole command with a multi-line dump) or a hang.
//!
//! How it works: [`Faults::install`] sets the device's uncaptured-error handler and its
//! device-lost callback; both keep the first fault of the gravest kind (later ones are its
//! consequences: a buffer that could not be allocated makes every bind group that uses it
//! invalid; a lost device, reported when it is next polled, invalidates everything, so a loss
//! replaces an earlier error). The fault is sticky:
//! [`GpuContext::check`] returns it from then on, so no result computed after it reaches the
//! host. Two sizes can be capped below the adapter's own limits by environment variables
//! (`1048576`, `512K`, `64M`, `2G`):
//! - `CSSC_GPU_MEMORY`: the bytes of buffers the pool may hold at once. A request past it is an
//!   out-of-memory fault, as on a smaller GPU (several `cssc batch` workers sharing one GPU can
//!   each be held to a share).
//! - `CSSC_MAX_BINDING`: the largest storage binding, so that the chunked paths (back-projection
//!   bands, cloud chunks, splat bands) run on small inputs.

use super::GpuContext;
use anyhow::{bail, Result};
use std::sync::{Arc, Mutex};

/// The first fault a device reported (of the gravest kind, see [`Kind`]), shared with its
/// callbacks.
#[derive(Clone, Default)]
pub struct Faults(Arc<Mutex<Option<(Kind, String)>>>);

/// What went wrong, least grave first.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Kind {
    Validation,
    Internal,
    OutOfMemory,
    Lost,
}

impl Faults {
    /// Catch `device`'s errors and its loss (`adapter` names it in the messages).
    pub fn install(&self, device: &wgpu::Device, adapter: &str) {
        let (me, name) = (self.clone(), adapter.to_string());
        device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
            let (kind, msg) = match &e {
                wgpu::Error::OutOfMemory { .. } => (
                    Kind::OutOfMemory,
                    format!("GPU out of memory on {name}: {}", one_line(&e.to_string())),
                ),
                wgpu::Error::Validation { description, .. } => (
                    Kind::Validation,
                    format!("GPU error on {name}: {}", one_line(description)),
                ),
                wgpu::Error::Internal { description, .. } => (
                    Kind::Internal,
                    format!("GPU internal error on {name}: {}", one_line(description)),
                ),
            };
            me.record(kind, msg);
        }));
        let (me, name) = (self.clone(), adapter.to_string());
        device.set_device_lost_callback(move |reason, msg| {
            let why = match reason {
                wgpu::DeviceLostReason::Destroyed => "destroyed",
                _ => "lost",
            };
            me.record(
                Kind::Lost,
                format!(
                    "GPU device {why} on {name}{}",
                    if msg.trim().is_empty() {
                        String::new()
                    } else {
                        format!(": {}", one_line(&msg))
                    }
                ),
            );
        });
    }

    /// Keep `msg` unless a fault as grave or graver is already recorded.
    pub fn record(&self, kind: Kind, msg: String) {
        let mut f = self.0.lock().unwrap_or_else(|p| p.into_inner());
        if f.as_ref().is_none_or(|(k, _)| kind > *k) {
            *f = Some((kind, msg));
        }
    }

    /// The recorded fault, if any.
    pub fn first(&self) -> Option<String> {
        self.kind_and_message().map(|(_, m)| m)
    }

    fn kind_and_message(&self) -> Option<(Kind, String)> {
        self.0.lock().unwrap_or_else(|p| p.into_inner()).clone()
    }
}

/// Collapse a multi-line wgpu message into one line of at most 400 characters.
fn one_line(s: &str) -> String {
    let joined = s
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .collect::<Vec<_>>()
        .join("; ");
    match joined.char_indices().nth(400) {
        Some((i, _)) => format!("{}...", &joined[..i]),
        None => joined,
    }
}

/// A size from the environment: bytes, or a number with a K, M or G suffix (powers of 1024).
pub fn env_bytes(var: &str) -> Result<Option<u64>> {
    let Ok(v) = std::env::var(var) else {
        return Ok(None);
    };
    let t = v.trim();
    let (num, mult) = match t.chars().last().map(|c| c.to_ascii_uppercase()) {
        Some('K') => (&t[..t.len() - 1], 1u64 << 10),
        Some('M') => (&t[..t.len() - 1], 1 << 20),
        Some('G') => (&t[..t.len() - 1], 1 << 30),
        _ => (t, 1),
    };
    match num.trim().parse::<u64>() {
        Ok(n) if n > 0 => Ok(Some(n.saturating_mul(mult))),
        _ => bail!("{var}={v:?} is not a size (bytes, or a number with K, M or G)"),
    }
}

/// The one line an error of a command is reported as: the shared context's GPU fault when
/// there is one (the error is then its consequence), else the error's chain, on one line.
pub fn error_line(e: &anyhow::Error) -> String {
    GpuContext::shared_fault()
        .unwrap_or_else(|| format!("{e:#}"))
        .replace('\n', " ")
}

impl GpuContext {
    /// The fault the device reported, as an error (sticky; see the module docs).
    pub fn check(&self) -> Result<()> {
        match self.faults.kind_and_message() {
            None => Ok(()),
            Some((Kind::Lost, f)) => bail!("{f}"),
            Some(_) => {
                // an error may be the first sign of a loss, which a poll reports
                let _ = self.device.poll(wgpu::PollType::Poll);
                bail!("{}", self.faults.first().unwrap_or_default())
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::one_line;

    #[test]
    fn wgpu_messages_become_one_bounded_line() {
        assert_eq!(one_line("a\n\n  b  \nc"), "a; b; c");
        let long = "x".repeat(1000);
        assert_eq!(one_line(&long).len(), 403);
    }
}
