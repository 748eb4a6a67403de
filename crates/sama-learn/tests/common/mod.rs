//! What the Phase-1 and Phase-2 tests share: the vehicle, expert, environment and trajectory.
#![allow(dead_code)] // each test binary uses part of it

use sama_control::RtmpcConfig;
use sama_learn::collect::CollectSetup;
use sama_sim::{Scenario, Trajectory, Vehicle};

pub struct World {
    pub vehicle: Vehicle,
    pub expert: RtmpcConfig,
    pub scenario: Scenario,
    pub trajectory: Trajectory,
}

pub fn world() -> World {
    World {
        vehicle: Vehicle::hexacopter(),
        expert: RtmpcConfig::default(),
        scenario: Scenario::builtin("train").unwrap(),
        trajectory: Trajectory::heart(),
    }
}

impl World {
    pub fn setup(&self) -> CollectSetup<'_> {
        CollectSetup {
            vehicle: &self.vehicle,
            expert: &self.expert,
            scenario: &self.scenario,
            trajectory: &self.trajectory,
        }
    }
}
