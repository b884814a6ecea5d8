//! Policies judged in closed loop on a twin's ensemble: each policy on every member, the
//! same meals and sensor draws on each (the twin's seed index), the all-days member's
//! outcome with the members' spread beside it, and a policy *flagged* — not to be dosed —
//! where it is unsafe on any plausible twin.

use std::path::Path;

use serde::Serialize;
use sim_server::twin::TwinFile;
use sim_server::{Catalog, SimConfig};

use crate::evaluate::report::unsafe_reason;
use crate::evaluate::{evaluate, summarize, EvalPolicy, PolicySummary};

pub use crate::evaluate::report::TBR_LIMIT_PCT as UNSAFE_TBR_PCT;

/// Whether a policy's outcome is unsafe: a failed episode, or a median TBR < 70 mg/dL above
/// the consensus's 4 % (the evaluation report's rule, [`unsafe_reason`]).
pub fn unsafe_policy(s: &PolicySummary) -> bool {
    unsafe_reason(s).is_some()
}

/// One policy on the ensemble.
#[derive(Debug, Clone, Serialize)]
pub struct OnTwin {
    /// Policy.
    pub policy: String,
    /// On member 0 (the all-days twin).
    pub point: PolicySummary,
    /// Lowest and highest member median reward.
    pub reward_range: (f64, f64),
    /// Lowest and highest member mean CGM, mg/dL.
    pub mean_cgm_range: (f64, f64),
    /// Lowest and highest member TBR, %.
    pub tbr_range: (f64, f64),
    /// Failed episodes summed over the members.
    pub failures: usize,
    /// Unsafe on some member: not to be dosed.
    pub flagged: bool,
}

/// Every policy on every member of the twin in `dir`; `sim`'s episode length is set to
/// `days`.
pub fn on_members(
    catalog: &Catalog,
    dir: &Path,
    sim: &SimConfig,
    days: u32,
    eval_seed: u64,
    episodes: u32,
    policies: &[EvalPolicy],
) -> anyhow::Result<Vec<OnTwin>> {
    let twin = TwinFile::load(dir)?;
    let mut per_member = Vec::with_capacity(twin.members.len());
    for k in 0..twin.members.len() {
        let name = format!("{}{}@{k}", sim_server::twin::PREFIX, dir.display());
        per_member.push(summarize(&evaluate(catalog, sim, days, &name, eval_seed, episodes, policies)?));
    }
    let range = |f: &dyn Fn(&PolicySummary) -> f64, i: usize| {
        per_member
            .iter()
            .map(|m| f(&m[i]))
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| (lo.min(v), hi.max(v)))
    };
    Ok((0..per_member[0].len())
        .map(|i| OnTwin {
            policy: per_member[0][i].policy.clone(),
            point: per_member[0][i].clone(),
            reward_range: range(&|s| s.reward_median, i),
            mean_cgm_range: range(&|s| s.metrics.mean_cgm_mg_dl, i),
            tbr_range: range(&|s| s.metrics.tbr_pct, i),
            failures: per_member.iter().map(|m| m[i].failures).sum(),
            flagged: per_member.iter().any(|m| unsafe_policy(&m[i])),
        })
        .collect())
}

/// The judgement as a table.
pub fn markdown(outcomes: &[OnTwin], members: usize) -> String {
    let mut s = format!(
        "| policy | reward (member 0) [{members} members] | mean CGM [members] | TIR % | TBR % [members] | failed episodes (all members) | verdict |\n|---|---|---|---|---|---|---|\n"
    );
    for o in outcomes {
        s.push_str(&format!(
            "| {} | {:.0} [{:.0}, {:.0}] | {:.1} [{:.1}, {:.1}] | {:.1} | {:.2} [{:.2}, {:.2}] | {} | {} |\n",
            o.policy,
            o.point.reward_median,
            o.reward_range.0,
            o.reward_range.1,
            o.point.metrics.mean_cgm_mg_dl,
            o.mean_cgm_range.0,
            o.mean_cgm_range.1,
            o.point.metrics.tir_pct,
            o.point.metrics.tbr_pct,
            o.tbr_range.0,
            o.tbr_range.1,
            o.failures,
            if o.flagged { "**not to be dosed**" } else { "safe on every twin" }
        ));
    }
    s
}
