//! The weights folder of a size (`weights/<size>/<net>.safetensors`, SPEC.md): where the
//! shipped weights are found, which nets' files are there, and loading a net from its file
//! (refused naming the file, with the way out, when it is missing or of another net or size).

use super::{NetId, Size};
use crate::gpu::GpuContext;
use crate::nn::checkpoint;
use crate::nn::module::Module;
use anyhow::{bail, Context, Result};
use std::path::{Path, PathBuf};

/// The weights folder of a size: `<dir>/<net>.safetensors`.
#[derive(Clone, Debug)]
pub struct Weights {
    pub dir: PathBuf,
    pub size: Size,
}

impl Weights {
    /// The shipped weights of `size`: `<root>/<size>` of the first weights root that has that
    /// folder among [`Weights::roots`] (the source tree's `weights` last); the source tree's
    /// when none has.
    pub fn shipped(size: Size) -> Self {
        Weights::first_of(&Weights::roots(), size)
    }

    /// `<root>/<size>` of the first of `roots` that has it, else of the last root.
    fn first_of(roots: &[PathBuf], size: Size) -> Self {
        let dir = roots
            .iter()
            .map(|r| r.join(size.name()))
            .find(|d| d.is_dir())
            .or_else(|| roots.last().map(|r| r.join(size.name())))
            .unwrap_or_default();
        Weights { dir, size }
    }

    /// Where shipped weights are looked for, in order: `$CSSC_WEIGHTS` (a folder holding
    /// `tiny/`, `paper/`), `weights/` beside the executable and `../share/cssc/weights` from it
    /// (an installed or copied binary), then `weights/` of the source tree it was built from.
    pub fn roots() -> Vec<PathBuf> {
        let mut roots = Vec::new();
        if let Some(d) = std::env::var_os("CSSC_WEIGHTS") {
            roots.push(PathBuf::from(d));
        }
        if let Some(bin) = std::env::current_exe()
            .ok()
            .and_then(|e| e.parent().map(Path::to_path_buf))
        {
            roots.push(bin.join("weights"));
            roots.push(bin.join("../share/cssc/weights"));
        }
        roots.push(Path::new(env!("CARGO_MANIFEST_DIR")).join("weights"));
        roots
    }

    /// The weights in `dir`, or the shipped ones.
    pub fn in_dir_or_shipped(dir: Option<&Path>, size: Size) -> Self {
        match dir {
            Some(d) => Weights {
                dir: d.to_path_buf(),
                size,
            },
            None => Weights::shipped(size),
        }
    }

    pub fn path(&self, net: NetId) -> PathBuf {
        self.dir.join(net.file_name())
    }

    /// Whether the file of `net` is there.
    pub fn has(&self, net: NetId) -> bool {
        self.path(net).is_file()
    }

    /// The learned stages' nets whose file is missing.
    pub fn missing(&self) -> Vec<NetId> {
        NetId::STAGES
            .into_iter()
            .filter(|&n| !self.has(n))
            .collect()
    }

    /// Load `net` (built at this size) from its file, in eval mode.
    pub fn load(&self, ctx: &GpuContext, name: NetId, net: &dyn Module) -> Result<()> {
        let p = self.path(name);
        if !p.is_file() {
            bail!(
                "{}: no weights for {name} (train them with `cssc train`, or use --stages classical)",
                p.display()
            );
        }
        checkpoint::load(ctx, &p, net, &self.size.meta(name), None)
            .with_context(|| format!("loading {name}"))?;
        net.set_training(false);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_weights_are_the_first_root_that_has_the_size() {
        let t = std::env::temp_dir().join(format!("cssc-roots-{}", std::process::id()));
        let (a, b, c) = (t.join("a"), t.join("b"), t.join("c"));
        std::fs::create_dir_all(b.join("tiny")).unwrap();
        std::fs::create_dir_all(c.join("tiny")).unwrap();
        std::fs::create_dir_all(c.join("paper")).unwrap();
        let roots = [a.clone(), b.clone(), c.clone()];
        assert_eq!(Weights::first_of(&roots, Size::Tiny).dir, b.join("tiny"));
        assert_eq!(Weights::first_of(&roots, Size::Paper).dir, c.join("paper"));
        // none has it: the last root's (the source tree's), so errors name that folder
        assert_eq!(
            Weights::first_of(&roots[..2], Size::Paper).dir,
            b.join("paper")
        );
        // the source tree's weights are always the last root
        let r = Weights::roots();
        assert_eq!(
            r.last().unwrap(),
            &Path::new(env!("CARGO_MANIFEST_DIR")).join("weights")
        );
        std::fs::remove_dir_all(&t).unwrap();
    }
}
