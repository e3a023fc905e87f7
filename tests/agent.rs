//! The view-planning agent: A3C and DQN updates on a fixture MDP move the policy toward the
//! rewarded view, masked (used) views are never chosen, a resumed run ends with exactly the
//! parameters of an uninterrupted one, and a trained agent plans `cssc complete`.

mod common;

use common::{cssc, fresh, read_json, s, write_demo_input, Rng};
use cssc::agent::env::{Environment, Episode, Fixture, Obs};
use cssc::agent::global::HostParams;
use cssc::agent::planner::{best, policy, sample, scores};
use cssc::agent::{a3c, dqn};
use cssc::gpu::GpuContext;
use cssc::nets::planner_net::{PlannerConfig, PlannerNet};
use cssc::nets::{NetId, Size};
use cssc::nn::checkpoint;
use std::path::Path;

const GOOD: usize = 7;

fn fixture() -> Fixture {
    Fixture {
        ctx: GpuContext::new().unwrap(),
        resolution: PlannerConfig::new(Size::Toy).resolution as u32,
        good: GOOD,
        length: 2,
    }
}

/// The first state of the fixture and the net's policy (or Q-values) on it.
fn first_scores(params: &HostParams, dqn: bool) -> (Vec<f32>, Obs) {
    let mut env = fixture();
    let net = PlannerNet::new(env.ctx(), PlannerConfig::new(Size::Toy), dqn, 0).unwrap();
    params.write(env.ctx(), &net).unwrap();
    let ep = env.begin(0).unwrap();
    let obs = ep.obs().unwrap();
    let ctx = ep.ctx();
    (scores(ctx, &net, &obs).unwrap().0, obs)
}

fn a3c_options(dir: &Path, episodes: u64) -> a3c::Options {
    let mut o = a3c::Options::new(dir.to_path_buf(), "a3c", "toy", episodes, 3);
    o.workers = 2;
    o.t_max = 2;
    o.lr = 1e-2;
    o.ckpt_every = 1;
    o
}

fn dqn_options(dir: &Path, episodes: u64) -> dqn::Options {
    let mut o = dqn::Options::new(dir.to_path_buf(), "toy", episodes, 3);
    o.lr = 1e-2;
    o.batch = 4;
    o.replay = 32;
    o.warmup = 4;
    o.target_every = 4;
    o.eps_episodes = 20;
    o.ckpt_every = 2;
    o
}

fn no_save(_: &HostParams, _: &cssc::agent::log::AgentState) -> anyhow::Result<()> {
    Ok(())
}

#[test]
fn a3c_updates_move_the_policy_toward_the_rewarded_view() {
    let dir = fresh("agent_a3c_learns");
    let cfg = PlannerConfig::new(Size::Toy);
    let mut o = a3c_options(&dir, 150);
    o.entropy = 0.0;
    let run = a3c::train(|_| Ok(fixture()), &cfg, &o, no_save).unwrap();
    assert!(run.state.episodes >= 40 && run.state.updates > 0);
    let init = {
        let env = fixture();
        let net = PlannerNet::new(env.ctx(), cfg.clone(), false, 3).unwrap();
        HostParams::read(env.ctx(), &net).unwrap()
    };
    let (before, obs) = first_scores(&init, false);
    let (after, _) = first_scores(&run.params, false);
    let (pb, pa) = (policy(&before, &obs.used), policy(&after, &obs.used));
    eprintln!(
        "pi(c{}) before {:.3}, after {:.3}",
        GOOD + 1,
        pb[GOOD],
        pa[GOOD]
    );
    assert!(pa[GOOD] > 2.0 * pb[GOOD], "{pb:?} -> {pa:?}");
    // the logs a run leaves
    for f in [
        "episodes.csv",
        "state.json",
        "log.json",
        "curves.png",
        "a3c.resume.safetensors",
    ] {
        assert!(dir.join(f).is_file(), "{f}");
    }
}

#[test]
fn dqn_updates_move_q_toward_the_rewarded_view() {
    let dir = fresh("agent_dqn_learns");
    let cfg = PlannerConfig::new(Size::Toy);
    let run = dqn::train(fixture(), &cfg, &dqn_options(&dir, 40), no_save).unwrap();
    assert!(run.state.updates > 20);
    let (q, obs) = first_scores(&run.params, true);
    eprintln!("Q {q:?}");
    assert_eq!(best(&q, &obs.used), Some(GOOD), "{q:?}");
}

#[test]
fn masked_views_are_never_chosen() {
    let mut rng = Rng::new(5);
    for _ in 0..2000 {
        let scores: Vec<f32> = (0..20).map(|_| rng.range(-5.0, 5.0)).collect();
        let used: Vec<bool> = (0..20).map(|_| rng.uniform() < 0.6).collect();
        if used.iter().all(|&u| u) {
            assert_eq!(best(&scores, &used), None);
            continue;
        }
        let p = policy(&scores, &used);
        assert!((p.iter().sum::<f64>() - 1.0).abs() < 1e-9);
        let v = sample(&p, rng.uniform_f64());
        assert!(!used[v] && !used[best(&scores, &used).unwrap()]);
    }
    // the nets themselves put used views out of reach
    let mut env = fixture();
    let net = PlannerNet::new(env.ctx(), PlannerConfig::new(Size::Toy), false, 1).unwrap();
    let mut ep = env.begin(0).unwrap();
    for v in [GOOD, 0, 19] {
        ep.step(v).unwrap();
    }
    let obs = ep.obs().unwrap();
    let (sc, value) = scores(ep.ctx(), &net, &obs).unwrap();
    assert!(value.is_some());
    for v in [GOOD, 0, 19] {
        assert!(sc[v] <= -1e8 && policy(&sc, &obs.used)[v] == 0.0);
    }
    assert!(ep.step(GOOD).is_err(), "a used view is refused");
}

#[test]
fn the_planner_input_is_color_depth_and_one_hot_labels() {
    let mut env = fixture();
    let ep = env.begin(0).unwrap();
    let obs = ep.obs().unwrap();
    let planes = obs.planes();
    let r = obs.resolution();
    let px = r * r;
    assert_eq!(planes.len(), 20 * Obs::CHANNELS * px);
    let m = &obs.maps[3];
    for i in 0..px {
        let at = |c: usize| planes[3 * Obs::CHANNELS * px + c * px + i];
        if m.is_hole(i) {
            assert!((0..Obs::CHANNELS).all(|c| at(c) == 0.0));
        } else {
            assert_eq!(at(0), m.rgb[i][0] as f32 / 255.0);
            assert_eq!(at(3), m.depth[i] * cssc::nets::inputs::DEPTH_SCALE);
            let hot: Vec<usize> = (4..Obs::CHANNELS).filter(|&c| at(c) == 1.0).collect();
            assert_eq!(hot, vec![4 + m.label[i] as usize]);
        }
    }
}

/// Episode rows without the seconds column.
fn rows(dir: &Path) -> Vec<String> {
    std::fs::read_to_string(dir.join("episodes.csv"))
        .unwrap()
        .lines()
        .map(|l| l.rsplit_once(',').unwrap().0.to_string())
        .collect()
}

#[test]
fn a3c_resume_gives_the_parameters_of_an_uninterrupted_run() {
    let cfg = PlannerConfig::new(Size::Toy);
    let (a, b) = (fresh("agent_a3c_whole"), fresh("agent_a3c_halves"));
    let whole = a3c::train(|_| Ok(fixture()), &cfg, &a3c_options(&a, 12), no_save).unwrap();
    let half = a3c::train(|_| Ok(fixture()), &cfg, &a3c_options(&b, 6), no_save).unwrap();
    assert!(half.state.episodes < whole.state.episodes);
    let mut o = a3c_options(&b, 12);
    o.resume = true;
    let rest = a3c::train(|_| Ok(fixture()), &cfg, &o, no_save).unwrap();
    assert_eq!(rest.state.episodes, whole.state.episodes);
    assert_eq!(rest.state.updates, whole.state.updates);
    assert_eq!(rest.state.returns, whole.state.returns);
    assert!(
        rest.params == whole.params,
        "parameters differ after resume"
    );
    assert_eq!(rows(&a), rows(&b));
    // a different seed is refused
    let mut o = a3c_options(&b, 14);
    o.resume = true;
    o.seed = 4;
    let e = a3c::train(|_| Ok(fixture()), &cfg, &o, no_save)
        .err()
        .unwrap();
    assert!(format!("{e:#}").contains("same"), "{e:#}");
}

#[test]
fn dqn_resume_gives_the_parameters_of_an_uninterrupted_run() {
    let cfg = PlannerConfig::new(Size::Toy);
    let (a, b) = (fresh("agent_dqn_whole"), fresh("agent_dqn_halves"));
    let whole = dqn::train(fixture(), &cfg, &dqn_options(&a, 12), no_save).unwrap();
    dqn::train(fixture(), &cfg, &dqn_options(&b, 6), no_save).unwrap();
    let mut o = dqn_options(&b, 12);
    o.resume = true;
    let rest = dqn::train(fixture(), &cfg, &o, no_save).unwrap();
    assert_eq!(rest.state.updates, whole.state.updates);
    assert!(
        rest.params == whole.params,
        "parameters differ after resume"
    );
    assert_eq!(rows(&a), rows(&b));
}

#[test]
fn cssc_complete_plans_with_an_agent() {
    let dir = fresh("agent_complete");
    std::fs::create_dir_all(&dir).unwrap();
    let f = write_demo_input(&dir);
    // an (untrained) tiny actor-critic in a weights folder of its own
    let w = dir.join("weights");
    std::fs::create_dir_all(&w).unwrap();
    let ctx = common::ctx();
    let net = PlannerNet::new(ctx, PlannerConfig::new(Size::Tiny), false, 9).unwrap();
    let meta = Size::Tiny.meta(NetId::AgentA3c);
    checkpoint::save(ctx, &w.join("agent_a3c.safetensors"), &net, &meta, None).unwrap();
    let out = dir.join("out");
    let mut args = vec!["complete", "--config", "tiny", "--stages", "classical"];
    args.extend(f.args());
    args.extend(["--weights", s(&w), "--max-views", "3", "-o", s(&out)]);
    let (ok, _, err) = cssc(&args);
    assert!(ok, "{err}");
    let r = read_json(&out.join("report.json"));
    // `auto` takes the agent whose weights are there
    assert_eq!(r["planner"], "a3c", "{r}");
    let views: Vec<u64> = r["chosen_views"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_u64().unwrap())
        .collect();
    assert_eq!(views.len(), 3, "{r}");
    let mut distinct = views.clone();
    distinct.sort();
    distinct.dedup();
    assert_eq!(distinct.len(), 3, "a view chosen twice: {views:?}");
    assert!(r["stop_reason"].as_str().unwrap().contains("budget"), "{r}");
    // a planner whose weights are missing fails with the command that makes them
    let out2 = dir.join("out2");
    let mut args = vec!["complete", "--config", "tiny", "--stages", "classical"];
    args.extend(f.args());
    args.extend(["--weights", s(&w), "--planner", "dqn", "-o", s(&out2)]);
    let (ok, _, err) = cssc(&args);
    assert!(!ok && err.contains("cssc train agent --algo dqn"), "{err}");
}

#[test]
fn a3c_and_dqn_start_from_an_init_policy() {
    let cfg = PlannerConfig::new(Size::Toy);
    let trained = a3c::train(
        |_| Ok(fixture()),
        &cfg,
        &a3c_options(&fresh("agent_init_a"), 12),
        no_save,
    )
    .unwrap()
    .params;
    // a run of no episodes from `init` ends where it started
    let mut o = a3c_options(&fresh("agent_init_b"), 0);
    o.init = Some(trained.clone());
    let same = a3c::train(|_| Ok(fixture()), &cfg, &o, no_save).unwrap();
    assert!(same.params == trained, "the init policy was not kept");
    let fresh_run = a3c::train(
        |_| Ok(fixture()),
        &cfg,
        &a3c_options(&fresh("agent_init_c"), 0),
        no_save,
    )
    .unwrap();
    assert!(fresh_run.params != trained);
    // parameters of another net are refused
    let mut wrong = trained.clone();
    wrong.shapes[0].push(1);
    o.init = Some(wrong);
    let e = a3c::train(|_| Ok(fixture()), &cfg, &o, no_save)
        .err()
        .unwrap();
    assert!(format!("{e:#}").contains("--init"), "{e:#}");
    // DQN: its online net starts from the init values
    let q = dqn::train(
        fixture(),
        &cfg,
        &dqn_options(&fresh("agent_init_d"), 4),
        no_save,
    )
    .unwrap()
    .params;
    let mut o = dqn_options(&fresh("agent_init_e"), 0);
    o.init = Some(q.clone());
    let r = dqn::train(fixture(), &cfg, &o, no_save).unwrap();
    assert!(r.params == q, "the init Q-net was not kept");
}
