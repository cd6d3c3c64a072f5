//! The Rapier sets of one world, its integration parameters, and the step that turns a panic
//! or a quarantined body inside Rapier into an unstable world.

use nalgebra::Vector3;
use rapier3d_f64::prelude::*;

use crate::math::to_parry_vector;
use crate::sim::protocol::ProtocolParams;

use super::*;

/// Every Rapier set of a world. All fields are `Clone`, so a snapshot is a clone
/// (`PhysicsPipeline` is not, and holds only workspace: a fresh one per phase is safe).
#[derive(Clone)]
pub(crate) struct Sets {
    pub params: IntegrationParameters,
    pub islands: IslandManager,
    pub broad_phase: BroadPhaseBvh,
    pub narrow_phase: NarrowPhase,
    pub bodies: RigidBodySet,
    pub colliders: ColliderSet,
    pub impulse_joints: ImpulseJointSet,
    pub multibody_joints: MultibodyJointSet,
    pub soft_bodies: SoftBodySet,
    pub ccd: CCDSolver,
    /// Which hand links may touch each other (shared by snapshots).
    pub self_contacts: std::sync::Arc<SelfContactFilter>,
    /// Whether the next step starts every contact from zero impulse instead of warm-starting
    /// from the last step's (cleared by that step).
    pub cold_start: bool,
}

impl Sets {
    pub(super) fn new(params: IntegrationParameters, self_contacts: SelfContactFilter) -> Self {
        Self {
            self_contacts: std::sync::Arc::new(self_contacts),
            cold_start: false,
            params,
            islands: IslandManager::new(),
            broad_phase: BroadPhaseBvh::new(),
            narrow_phase: NarrowPhase::new(),
            bodies: RigidBodySet::new(),
            colliders: ColliderSet::new(),
            impulse_joints: ImpulseJointSet::new(),
            multibody_joints: MultibodyJointSet::new(),
            soft_bodies: SoftBodySet::new(),
            ccd: CCDSolver::new(),
        }
    }

    /// One step under `gravity` (m/s²). False when Rapier quarantined a body (its pose or
    /// velocity became NaN/inf; Rapier resets and disables it, so positions never show NaN)
    /// or panicked: rapier3d 0.36.1 clamps a multibody motor impulse between NaN bounds
    /// (`unit_joint_motor_constraint`) when a link's state has gone NaN before quarantine
    /// catches it, seen with 6 substeps per step. The world is then inconsistent and the
    /// caller stops using it.
    pub fn step(&mut self, pipeline: &mut PhysicsPipeline, gravity: Vector3<f64>) -> bool {
        let warmstart = self.params.warmstart_coefficient;
        if std::mem::take(&mut self.cold_start) {
            self.params.warmstart_coefficient = 0.0;
        }
        quiet_rapier_panics();
        IN_RAPIER_STEP.set(true);
        let stepped = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            pipeline.step(
                to_parry_vector(&gravity),
                &self.params,
                &mut self.islands,
                &mut self.broad_phase,
                &mut self.narrow_phase,
                &mut self.bodies,
                &mut self.colliders,
                &mut self.impulse_joints,
                &mut self.multibody_joints,
                &mut self.soft_bodies,
                &mut self.ccd,
                &*self.self_contacts,
                &(),
            )
        }));
        IN_RAPIER_STEP.set(false);
        self.params.warmstart_coefficient = warmstart;
        stepped.is_ok() && pipeline.quarantine().is_empty()
    }
}

thread_local! {
    /// Whether this thread is inside [`Sets::step`], whose panics are caught and reported as
    /// an unstable simulation.
    static IN_RAPIER_STEP: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// Installs (once per process) a panic hook that turns a panic inside [`Sets::step`] into one
/// warning line instead of the default hook's message and backtrace on stderr: the panic is
/// caught and becomes the result `unstable_simulation`, so it is not a crash. Every other
/// panic goes to the hook that was installed before.
pub(super) fn quiet_rapier_panics() {
    static INSTALL: std::sync::Once = std::sync::Once::new();
    INSTALL.call_once(|| {
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if IN_RAPIER_STEP.get() {
                tracing::warn!("rapier panicked inside a simulation step ({info}); the grasp's phase ends as unstable_simulation");
            } else {
                previous(info);
            }
        }));
    });
}

/// Integration parameters of the protocol: stiff contacts for centimetre-scale grasps and
/// no contact recycling, so that manifold distances stay fresh for reporting; a hand with
/// closed loops (`looped`) takes the protocol's passes for loops.
pub(crate) fn integration_parameters(
    params: &ProtocolParams,
    looped: bool,
) -> IntegrationParameters {
    let for_loops = |own: usize, protocol: usize| if looped && own > 0 { own } else { protocol };
    let i = &params.integration;
    let substeps = for_loops(i.loop_solver_iterations, i.solver_iterations);
    let passes = for_loops(i.loop_pgs_iterations, i.solver_pgs_iterations);
    let mut p = IntegrationParameters {
        dt: params.integration.dt_s,
        num_solver_iterations: substeps,
        num_internal_pgs_iterations: passes,
        contact_recycling: false,
        // Per-point Coulomb friction for contacts with fixed hand links too (multibody links
        // always use it): the reported friction forces are read per contact point.
        friction_model: FrictionModel::Coulomb,
        // length_unit stays 1 (m), so the normalized distance is the distance in metres.
        normalized_prediction_distance: params.contacts.prediction_distance_m,
        normalized_max_corrective_velocity: params.contacts.max_corrective_velocity_m_s,
        ..IntegrationParameters::default()
    };
    let softness = SpringCoefficients::new(
        params.contacts.contact_frequency_hz,
        params.contacts.contact_damping_ratio,
    );
    p.contact_softness = softness;
    p.static_contact_softness = softness;
    p
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::{ContactParams, IntegrationParams};

    /// Every integration parameter of the protocol reaches Rapier as given.
    #[test]
    fn protocol_integration_parameters_reach_rapier() {
        let params = ProtocolParams {
            integration: IntegrationParams {
                dt_s: 1.0 / 100.0,
                solver_iterations: 5,
                solver_pgs_iterations: 3,
                loop_solver_iterations: 20,
                loop_pgs_iterations: 8,
            },
            contacts: ContactParams {
                prediction_distance_m: 0.004,
                max_corrective_velocity_m_s: 0.5,
                ..Default::default()
            },
            ..ProtocolParams::default()
        };
        let rapier = integration_parameters(&params, false);
        assert_eq!(rapier.dt, 0.01);
        assert_eq!(
            (
                rapier.num_solver_iterations,
                rapier.num_internal_pgs_iterations
            ),
            (5, 3)
        );
        assert_eq!(rapier.normalized_prediction_distance, 0.004);
        assert_eq!(rapier.normalized_max_corrective_velocity, 0.5);
        assert_eq!(rapier.length_unit, 1.0);
        assert!(!rapier.contact_recycling);
        let looped = integration_parameters(&params, true);
        assert_eq!(
            (
                looped.num_solver_iterations,
                looped.num_internal_pgs_iterations
            ),
            (20, 8)
        );
    }
}
