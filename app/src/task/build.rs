//! Every phase's primitive and judge, built from the task file, the
//! grounded keypoints and the hand before an episode starts: where the hand
//! must be at each phase, the grasp aim per hand, the person who takes a
//! handed-over object.

use anyhow::{Context, Result};
use control::params::ControlParams;
use devices::sim::PersonTaker;
use devices::sim::scene::is_round;
use nalgebra::Vector3;

use super::judge::PhaseJudge;
use super::machine::{PhaseSlot, intern};
use super::primitives::handover::Handover;
use super::primitives::place::{Place, retreat_from};
use super::primitives::reach::{
    PolicyReach, ReachTarget, ScriptedReach, upright_cylinder_radius_m,
};
use super::primitives::transport::Transport;
use super::primitives::{Primitive, root_for_centre};
use super::run::EpisodeConfig;
use super::scene::{Keypoints, TaskWorld};
use super::spec::{PrimitiveKind, SuccessRule, TaskSpec};
use crate::policy::rollout::RolloutSync;
use crate::session::source::JointTargets;

/// A scripted reach as planned from the grounding: what its phase needs
/// when it begins — the operator's open hand, which the session's operator
/// scale is calibrated from, and (a reach after the task's first phase)
/// what [`replan_reach`] needs to plan it again from where the world stands
/// then.
#[derive(Clone, Debug)]
pub(super) struct ReachPlan {
    pub(super) open_hand: retarget::keypoints::Keypoints,
    /// Planned again when its phase begins (every reach but the first).
    pub(super) replan: bool,
    pub(super) body: usize,
    pub(super) target: ReachTarget,
    pub(super) aim: devices::sim::GraspAim,
    pub(super) seed: u64,
    pub(super) tolerance_m: f64,
    pub(super) lift_while_closing_m: f64,
}

pub(super) struct Built {
    pub(super) slots: Vec<PhaseSlot>,
    /// Per phase: its scripted reach, taken when the phase begins.
    pub(super) reaches: Vec<Option<ReachPlan>>,
    pub(super) judges: Vec<PhaseJudge>,
    pub(super) person: Option<PersonTaker>,
    pub(super) sync: Option<RolloutSync>,
}

/// Every phase's primitive and judge, built before the episode.
pub(super) fn build_phases(
    spec: &TaskSpec,
    world: &TaskWorld,
    keypoints: &Keypoints,
    config: &EpisodeConfig<'_>,
) -> Result<Built> {
    let hand = &world.hand;
    let params = match config.control {
        Some(p) => p,
        None => ControlParams::for_family(hand.family)?,
    };
    let q_lower: Vec<f64> = hand.model.dof_lower().collect();
    let rest = hand.model.rest_configuration();
    let q_open = JointTargets::from_slice(&rest).context("the hand has too many joints")?;
    let mut slots = Vec::with_capacity(spec.phases.len());
    let mut reaches = vec![None; spec.phases.len()];
    let mut judges = Vec::with_capacity(spec.phases.len());
    let mut person = None;
    let mut sync = None;
    // Where the hand will be when each phase starts (a reach scripts from
    // there), and how the carried object sits in it.
    let mut end = world.scene.start_root_in_world;
    let mut object_in_root = Vector3::zeros();
    let mut used_policy = false;
    for (i, p) in spec.phases.iter().enumerate() {
        let id = p.object.get_ref();
        let body = world
            .body(id, p.part)
            .with_context(|| format!("phase {}: the {id} has no such body", p.name))?;
        let kind = spec
            .body_of(id)
            .with_context(|| format!("phase {}: unknown object {id}", p.name))?;
        let half = world.half_height_m(body);
        let point = *keypoints
            .get(p.at.get_ref())
            .with_context(|| format!("phase {}: no keypoint {:?}", p.name, p.at.get_ref()))?
            + Vector3::from(p.offset_m);
        let primitive: Box<dyn Primitive> = match p.primitive {
            PrimitiveKind::ReachLift => {
                let centre = point - Vector3::new(0.0, 0.0, half);
                let grasp = kind.grasp_kind();
                let yaw = if is_round(grasp) {
                    0.0
                } else {
                    world.placement(id).map_or(0.0, |pl| pl.yaw_rad)
                };
                let target = ReachTarget {
                    kind: grasp,
                    centre_m: centre,
                    yaw_rad: yaw,
                    half_height_m: half,
                };
                let aim = aim_of(p, hand, grasp)?;
                let mut plan = ReachPlan {
                    open_hand: [Vector3::zeros(); retarget::keypoints::N_KEYPOINTS],
                    replan: i > 0,
                    body,
                    target,
                    aim,
                    seed: config.seed.wrapping_add(i as u64),
                    tolerance_m: p.tolerance_m.max(0.03),
                    lift_while_closing_m: p.lift_while_closing_m(&hand.name),
                };
                let reach = ScriptedReach::new(
                    hand,
                    target,
                    aim,
                    end,
                    plan.seed,
                    plan.tolerance_m,
                    plan.lift_while_closing_m,
                )
                .with_context(|| format!("phase {}: planning the reach", p.name))?;
                end = reach.lifted_root();
                object_in_root = reach.object_in_root_m();
                if config.policy.is_none() || used_policy {
                    plan.open_hand = reach.open_keypoints();
                    reaches[i] = Some(plan);
                }
                match config.policy {
                    Some(make) if !used_policy => {
                        used_policy = true;
                        let made = make(world, body)
                            .with_context(|| format!("phase {}: starting the policy", p.name))?;
                        sync = made.sync;
                        Box::new(PolicyReach::new(
                            made.source,
                            half,
                            upright_cylinder_radius_m(&grasp.spec()),
                        ))
                    }
                    _ => Box::new(reach),
                }
            }
            PrimitiveKind::Transport => {
                end = root_for_centre(
                    &end,
                    &object_in_root,
                    &(point + Vector3::new(0.0, 0.0, half)),
                );
                Box::new(Transport::new(params.steady_grasp, point, p.tolerance_m))
            }
            PrimitiveKind::Place => {
                let placed = root_for_centre(
                    &end,
                    &object_in_root,
                    &(point + Vector3::new(0.0, 0.0, half)),
                );
                end = retreat_from(&placed);
                Box::new(Place::new(point, p.tolerance_m, q_open))
            }
            PrimitiveKind::Handover => {
                let taker = PersonTaker::new(body, point + Vector3::new(0.0, 0.0, half));
                person = Some(taker);
                end = retreat_from(&end);
                Box::new(Handover::new(
                    params.handover,
                    &q_lower,
                    p.tolerance_m.max(0.03),
                ))
            }
        };
        slots.push(PhaseSlot {
            name: intern(&p.name),
            primitive,
            timeout_s: *p.timeout_s.get_ref(),
        });
        let mut j = PhaseJudge::new(&p.name, p.success.clone(), body, point, half);
        if let SuccessRule::Inside { object } = &p.success {
            j.container = world.body(object, None);
        }
        if let (SuccessRule::Received { .. }, Some(t)) = (&p.success, &person) {
            j.person_grip_m = Some(t.grip_in_world());
        }
        judges.push(j);
    }
    Ok(Built {
        slots,
        reaches,
        judges,
        person,
        sync,
    })
}

/// A later phase's scripted reach planned again when the phase begins:
/// from the hand root where it is now, toward the part where it lies now
/// (its top's height minus the planned half height, its axis's
/// position). The scripted operator stands in for the policy, which would
/// see the part through its cameras: a part the phases before nudged
/// (a cup dragged off the pile by the grasp of the one above) is reached
/// where it is, not where it was grounded. The world's truth is the
/// operator's eyes here, as it is for every scripted reach's plan.
/// `None` when the part has no pose (it is then reached as planned).
pub(super) fn replan_reach(
    world: &TaskWorld,
    plan: &ReachPlan,
    root_now: nalgebra::Isometry3<f64>,
) -> Result<Option<(ScriptedReach, f64)>> {
    let Some(centre) = world.sim.with_world(|w| {
        let (_, hi) = w.object_bounds(plan.body)?;
        let c = w.object_pose(plan.body)?.translation.vector;
        Some(Vector3::new(c.x, c.y, hi.z - plan.target.half_height_m))
    }) else {
        return Ok(None);
    };
    let moved_m = (centre - plan.target.centre_m).norm();
    let target = ReachTarget {
        centre_m: centre,
        ..plan.target
    };
    let reach = ScriptedReach::new(
        &world.hand,
        target,
        plan.aim,
        root_now,
        plan.seed,
        plan.tolerance_m,
        plan.lift_while_closing_m,
    )
    .context("re-planning the reach")?;
    Ok(Some((reach, moved_m)))
}

/// A reach phase's grasp aim for `hand`: the task file's own, else the
/// shipped one for the body's grasp kind.
pub fn aim_of(
    phase: &super::spec::PhaseSpec,
    hand: &retarget::Hand,
    grasp: devices::sim::ObjectKind,
) -> Result<devices::sim::GraspAim> {
    match phase.aim_for(&hand.name) {
        Some(a) => Ok(a),
        None => Ok(devices::sim::plan_grasp(hand, grasp)?),
    }
}

/// The force target f_d of the task's first reach-and-lift's aim (the
/// session's), N.
pub(super) fn force_target_n(spec: &TaskSpec, hand: &retarget::Hand) -> Result<Option<f64>> {
    let Some(p) = spec
        .phases
        .iter()
        .find(|p| p.primitive == PrimitiveKind::ReachLift)
    else {
        return Ok(None);
    };
    let id = p.object.get_ref();
    let kind = spec
        .body_of(id)
        .with_context(|| format!("phase {}: unknown object {id}", p.name))?;
    Ok(aim_of(p, hand, kind.grasp_kind())?.force_target_n)
}
