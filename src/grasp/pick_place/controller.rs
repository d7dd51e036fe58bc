//! The pick and place as a controller you step by hand: after each physics step it sees the
//! hand and the picked object, and says where the palm goes and how the fingers drive for the
//! next step. The core's own world ([`super::pick_and_place`]) and the Bevy plugin's
//! bevy_rapier world both run it, so that both move, decide and record alike.

use glam::Vec3;
use rapier3d::prelude::Shape;

use super::{Diagnosis, Phase, PickPlaceConfig, PickPlaceOutcome, Place, Sample};
use crate::error::Result;
use crate::grasp::Grasp;
use crate::grasp::approach_path;
use crate::grasp::gripper::Gripper;
use crate::grasp::hand::closing_speed;
use crate::pose::Pose;

/// What the controller sees after a step (core world frame).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Observation {
    /// The palm's pose.
    pub palm: Pose,
    /// Finger joint values, metres.
    pub q: [f32; 2],
    /// Whether each finger touches the picked object.
    pub touching: [bool; 2],
    /// The picked object's pose.
    pub object: Pose,
}

/// What to do for the next step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Command {
    /// The palm's kinematic target.
    pub palm: Pose,
    /// Finger closing speed, m/s (negative opens), under the force caps.
    pub speed: f32,
    /// The phase the command belongs to.
    pub phase: Phase,
}

/// One phase's straight palm motion, step by step, eased from rest to rest (a cosine ease,
/// as the grasp trial's lift): a motion that starts at full speed jerks a held object with the
/// acceleration of one step's change of speed (a 0.3 m/s carry on 240 Hz steps: 7 g), and
/// drops what the trial, which lifts eased, held.
#[derive(Clone, Copy, Debug)]
struct Segment {
    phase: Phase,
    from: Pose,
    to: Pose,
    steps: usize,
    done: usize,
}

impl Segment {
    fn new(phase: Phase, from: Pose, to: Pose, time: f32, dt: f32) -> Self {
        Segment {
            phase,
            from,
            to,
            steps: (time / dt).round().max(1.0) as usize,
            done: 0,
        }
    }

    /// The palm pose after the next step.
    fn advance(&mut self) -> Pose {
        self.done += 1;
        let linear = self.done as f32 / self.steps as f32;
        let s = 0.5 * (1.0 - (std::f32::consts::PI * linear).cos());
        Pose::new(
            self.from.rotation().slerp(self.to.rotation(), s),
            self.from.translation().lerp(self.to.translation(), s),
        )
        .expect("rigid")
    }

    fn finished(&self) -> bool {
        self.done >= self.steps
    }
}

/// How far the hand rises after closing, with the tool centre at `tcp` and the object's
/// origin at `object`: at least the config's lift, and enough that the object, swung to hang
/// straight below the grip, stays `carry_height` above the table.
pub(super) fn lift_height(
    config: &PickPlaceConfig,
    tcp: Vec3,
    object: Vec3,
    reach: f32,
    table: f32,
) -> f32 {
    let hang = (tcp - object).length() + reach;
    let needed = table + config.carry_height + hang - tcp.z;
    config.lift_height.max(needed)
}

/// Approach → close → lift → carry → place → open → retreat → settle, as in
/// [`super::pick_and_place`].
#[derive(Clone, Debug)]
pub struct PickPlaceController {
    config: PickPlaceConfig,
    /// Tool-centre frame in the palm frame.
    tcp: Pose,
    place: Place,
    /// The table's height, and how far the picked object reaches from its origin.
    table: f32,
    reach: f32,
    /// How far the hand rose after closing (set when the lift starts).
    lifted: f32,
    approach: Vec3,
    palm_start: Pose,
    palm_at_grasp: Pose,
    start_object: Pose,
    segment: Segment,
    speed: f32,
    held: bool,
    diagnosis: Diagnosis,
    /// Where the object was when the current phase began.
    phase_start_object: Pose,
    steps: usize,
    sample_every: usize,
    /// The phase of the step last commanded, and whether it ended its phase: the next
    /// observation is sampled for it.
    pending: Option<(Phase, bool)>,
    trajectory: Vec<Sample>,
    finished: bool,
}

impl PickPlaceController {
    /// Pick the object of `shape` now at `object` (world) with `grasp` (world) off the table
    /// `z = table` and set it down at `place`.
    pub fn new(
        gripper: &Gripper,
        grasp: &Grasp,
        place: &Place,
        (shape, object): (&dyn Shape, Pose),
        table: f32,
        config: &PickPlaceConfig,
    ) -> Result<Self> {
        let sphere = shape.compute_local_bounding_sphere();
        let reach = sphere.center().length() + sphere.radius();
        let tcp = grasp.pose()?;
        let approach = grasp.approach();
        let palm_at_grasp = gripper.palm_pose(&tcp);
        let palm_start =
            Pose::from_translation(-approach * config.approach_distance)?.compose(&palm_at_grasp);
        let dt = config.trial.dt;
        Ok(PickPlaceController {
            config: *config,
            tcp: gripper.tcp,
            place: *place,
            table,
            reach,
            lifted: config.lift_height,
            approach,
            palm_start,
            palm_at_grasp,
            start_object: object,
            segment: Segment::new(
                Phase::Approach,
                palm_start,
                palm_at_grasp,
                config.approach_time,
                dt,
            ),
            speed: -config.trial.close_speed,
            held: false,
            diagnosis: Diagnosis::default(),
            phase_start_object: object,
            steps: 0,
            sample_every: ((1.0 / config.sample_hz) / dt).round().max(1.0) as usize,
            pending: None,
            trajectory: Vec::new(),
            finished: false,
        })
    }

    /// Where the palm starts: back from the grasp along its approach.
    pub fn palm_start(&self) -> Pose {
        self.palm_start
    }

    /// Whether the open gripper, anywhere on its way in from where the approach starts to
    /// the grasp (judged every [`crate::grasp::APPROACH_STEP`]), intersects one of `objects` (shape and
    /// world pose): then nothing is run.
    pub fn blocked(&self, gripper: &Gripper, objects: &[(&dyn Shape, Pose)]) -> bool {
        let open = [gripper.fingers[0].upper, gripper.fingers[1].upper];
        let path = approach_path(
            &self.palm_at_grasp,
            self.approach,
            self.config.approach_distance,
        );
        objects.iter().any(|(shape, pose)| {
            path.iter()
                .any(|palm| gripper.intersects(palm, open, *shape, pose))
        })
    }

    /// The command for the next step, given the state after the last one; `None` once the
    /// object has had its time to settle.
    pub fn next(&mut self, seen: &Observation) -> Option<Command> {
        if let Some((phase, ended)) = self.pending.take() {
            self.record(seen, phase, ended);
        }
        if self.finished {
            return None;
        }
        if self.segment.finished() {
            match self.following(seen) {
                Some(segment) => self.segment = segment,
                None => {
                    self.finished = true;
                    return None;
                }
            }
        }
        let phase = self.segment.phase;
        if phase == Phase::Close {
            self.speed = closing_speed(self.speed, seen.touching);
        }
        let palm = self.segment.advance();
        self.steps += 1;
        // Closing is sampled at the regular rate only; every motion's last step is kept.
        self.pending = Some((phase, self.segment.finished() && phase != Phase::Close));
        Some(Command {
            palm,
            speed: self.speed,
            phase,
        })
    }

    fn record(&mut self, seen: &Observation, phase: Phase, ended: bool) {
        if ended || self.steps.is_multiple_of(self.sample_every) {
            self.trajectory.push(Sample {
                time: self.steps as f32 * self.config.trial.dt,
                phase,
                tcp: seen.palm.compose(&self.tcp),
                fingers: seen.q,
                object: seen.object,
            });
        }
    }

    /// The phase after the current one, set up from what is seen at its start.
    fn following(&mut self, seen: &Observation) -> Option<Segment> {
        self.diagnose(seen);
        let c = &self.config;
        let dt = c.trial.dt;
        let here = self.segment.to;
        let up = |height: f32| Pose::from_translation(Vec3::Z * height).expect("finite");
        let next = match self.segment.phase {
            Phase::Approach => {
                self.speed = c.trial.close_speed;
                Segment {
                    steps: (c.trial.close_time / dt).round() as usize,
                    ..Segment::new(Phase::Close, here, here, 0.0, dt)
                }
            }
            Phase::Close => {
                let tcp = here.compose(&self.tcp).translation();
                self.lifted =
                    lift_height(c, tcp, seen.object.translation(), self.reach, self.table);
                // As long as it must to keep the lift's peak acceleration.
                let time = c.lift_time * (self.lifted / c.lift_height).sqrt();
                Segment::new(Phase::Lift, here, up(self.lifted).compose(&here), time, dt)
            }
            Phase::Lift => {
                let target = self.place.centre();
                let at = seen.object.translation();
                let shift = Vec3::new(target.x - at.x, target.y - at.y, 0.0);
                let carried = Pose::from_translation(shift)
                    .expect("finite")
                    .compose(&here);
                let time = (shift.length() / c.carry_speed).max(dt);
                Segment::new(Phase::Carry, here, carried, time, dt)
            }
            Phase::Carry => {
                self.held = seen.touching == [true, true];
                let lowered = up(-(self.lifted - c.place_clearance)).compose(&here);
                let time = c.lift_time * (self.lifted / c.lift_height).sqrt();
                Segment::new(Phase::Place, here, lowered, time, dt)
            }
            Phase::Place => {
                self.speed = -c.trial.close_speed;
                Segment::new(Phase::Open, here, here, c.open_time, dt)
            }
            Phase::Open => {
                let retreat = Pose::from_translation(-self.approach * c.approach_distance)
                    .expect("finite")
                    .compose(&here);
                Segment::new(Phase::Retreat, here, retreat, c.approach_time, dt)
            }
            Phase::Retreat => Segment::new(Phase::Settle, here, here, c.settle_time, dt),
            Phase::Settle => return None,
        };
        // A zero-step close (no close time) passes straight on.
        if next.steps == 0 {
            self.segment = next;
            return self.following(seen);
        }
        Some(next)
    }

    /// Note what the end of the current phase shows.
    fn diagnose(&mut self, seen: &Observation) {
        let phase = self.segment.phase;
        let moved = (seen.object.translation() - self.phase_start_object.translation()).length();
        self.phase_start_object = seen.object;
        match phase {
            Phase::Approach => self.diagnosis.approach_push = moved,
            Phase::Close => self.diagnosis.close_push = moved,
            _ => {}
        }
        let deciding = matches!(phase, Phase::Close | Phase::Lift | Phase::Carry);
        if deciding && self.diagnosis.lost_after.is_none() && seen.touching != [true, true] {
            self.diagnosis.lost_after = Some(phase);
        }
    }

    /// The outcome once [`next`](Self::next) has returned `None`: `last` is the final state
    /// and `gap` the smallest finger–object distance then; `final_poses` are every object's.
    pub fn finish(self, last: &Observation, gap: f32, final_poses: Vec<Pose>) -> PickPlaceOutcome {
        let target = self.place.centre();
        let final_object = last.object;
        let distance = (final_object.translation().truncate() - target).length();
        let on_target = match self.place {
            Place::Spot(_) => distance <= self.config.tolerance,
            Place::Bin(bin) => bin.contains(final_object.translation()),
        };
        // Out of the hand (by geometry: a contact pair can outlive the contact it was made for)
        // and, on a spot, on the table: no higher than when it was picked (plus a little). In a
        // bin it may lie on the objects placed there before it.
        let resting = gap > 1e-3
            && match self.place {
                Place::Spot(_) => {
                    final_object.translation().z < self.start_object.translation().z + 0.02
                }
                Place::Bin(_) => true,
            };
        PickPlaceOutcome {
            collided_open: false,
            held: self.held,
            placed: self.held && resting && on_target,
            distance,
            final_object,
            final_poses,
            diagnosis: self.diagnosis,
            trajectory: self.trajectory,
        }
    }

    /// The outcome when [`blocked`](Self::blocked): nothing moved.
    pub fn blocked_outcome(&self, poses: Vec<Pose>) -> PickPlaceOutcome {
        PickPlaceOutcome {
            collided_open: true,
            held: false,
            placed: false,
            distance: (self.start_object.translation().truncate() - self.place.centre()).length(),
            final_object: self.start_object,
            final_poses: poses,
            diagnosis: Diagnosis::default(),
            trajectory: Vec::new(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_motion_starts_and_ends_at_rest_and_reaches_its_target() {
        let from = Pose::IDENTITY;
        let to = Pose::from_translation(Vec3::new(0.3, 0.0, 0.15)).unwrap();
        let mut segment = Segment::new(Phase::Carry, from, to, 1.0, 0.01);
        let path: Vec<Vec3> = (0..segment.steps)
            .map(|_| segment.advance().translation())
            .collect();
        assert!(segment.finished());
        assert!((path[99] - to.translation()).length() < 1e-6);
        let step = |k: usize| (path[k + 1] - path[k]).length();
        let mean = to.translation().length() / 100.0;
        // Under a tenth of the mean step at either end, π/2 times it in the middle.
        assert!(path[0].length() < 0.1 * mean && step(98) < 0.1 * mean);
        assert!((step(49) / mean - std::f32::consts::FRAC_PI_2).abs() < 0.01);
    }
}
