//! Grasp trials on simple objects whose outcome is known.

use super::*;
use crate::grasp::grasp_frame;
use crate::grasp::gripper::project_gripper_path;

fn gripper() -> Gripper {
    Gripper::load(project_gripper_path(8)).unwrap()
}

fn cuboid(half: Vec3) -> GraspObject {
    GraspObject::new(SharedShape::cuboid(half.x, half.y, half.z))
}

/// Closing along x, approaching from above (−z), tool centre at `at`.
fn top_grasp(at: Vec3) -> Grasp {
    Grasp {
        position: at,
        rotation: grasp_frame(Vec3::X, -Vec3::Z),
        width: 0.0,
        score: 0.0,
    }
}

#[test]
fn a_centred_grasp_on_a_small_box_holds() {
    let g = gripper();
    let object = cuboid(Vec3::splat(0.025));
    let config = TrialConfig::default();
    let grasp = top_grasp(Vec3::ZERO);
    let outcome = run_trial(&g, &object, &grasp.pose().unwrap(), &config);
    assert!(!outcome.collided_open);
    assert!(outcome.held, "{outcome:?}");
    // The fingers stopped on the box faces and never left the URDF's range.
    let closed = outcome.closed.unwrap();
    assert!(
        (closed.q[0] - 0.025).abs() < 0.002 && (closed.q[1] - 0.025).abs() < 0.002,
        "{:?}",
        closed.q
    );
    for (k, (lo, hi)) in outcome.finger_travel.iter().enumerate() {
        let f = &g.fingers[k];
        assert!(
            *lo >= f.lower - 1e-3 && *hi <= f.upper + 1e-3,
            "finger {k} travelled {lo}..{hi}"
        );
    }
    // Lifted with the hand: the box rose about 10 cm.
    let end = outcome.end.unwrap();
    assert!(end.object.translation().z > 0.08, "{:?}", end.object);
    let s = score(&g, &object, &grasp, 20, 7, &config).unwrap();
    assert!(s >= 0.9, "score {s}");
    assert_eq!(
        s,
        score(&g, &object, &grasp, 20, 7, &config).unwrap(),
        "same seed, same score"
    );
}

#[test]
fn bad_grasps_score_low() {
    let g = gripper();
    let config = TrialConfig::default();
    // Wider than the 8 cm stroke: the open fingers already hit it.
    let wide = cuboid(Vec3::new(0.05, 0.025, 0.025));
    assert!(score(&g, &wide, &top_grasp(Vec3::ZERO), 10, 1, &config).unwrap() <= 0.1);
    assert!(run_trial(&g, &wide, &top_grasp(Vec3::ZERO).pose().unwrap(), &config).collided_open);
    // Nothing between the fingers.
    let small = cuboid(Vec3::splat(0.025));
    assert!(
        score(
            &g,
            &small,
            &top_grasp(Vec3::new(0.0, 0.15, 0.0)),
            10,
            1,
            &config
        )
        .unwrap()
            <= 0.1
    );
    // At the very end of a long, heavy bar, closing across it: it twists out.
    let bar = cuboid(Vec3::new(0.25, 0.02, 0.02));
    let end = Grasp {
        position: Vec3::new(0.24, 0.0, 0.0),
        rotation: grasp_frame(Vec3::Y, -Vec3::Z),
        width: 0.04,
        score: 0.0,
    };
    let heavy = TrialConfig {
        object_density: 700.0,
        ..config
    };
    let centre = Grasp {
        position: Vec3::ZERO,
        ..end
    };
    let s_end = score(&g, &bar, &end, 10, 1, &heavy).unwrap();
    let s_centre = score(&g, &bar, &centre, 10, 1, &heavy).unwrap();
    assert!(s_end <= 0.1, "end grasp scored {s_end}");
    assert!(
        s_centre >= 0.9,
        "the same bar held at its centre scored {s_centre}"
    );
}

/// The squeeze force at which the trial's verdict on a centred box flips, found by bisection
/// between `lo` and `hi` newtons.
fn flip_force(object: &GraspObject, config: &TrialConfig, mut lo: f32, mut hi: f32) -> f32 {
    let g = gripper();
    let tcp = top_grasp(Vec3::ZERO).pose().unwrap();
    let holds = |force: f32| {
        let config = TrialConfig {
            finger_force: force,
            ..*config
        };
        run_trial(&g, object, &tcp, &config).held
    };
    assert!(!holds(lo), "already holds at {lo} N");
    assert!(holds(hi), "does not hold at {hi} N");
    for _ in 0..7 {
        let mid = 0.5 * (lo + hi);
        if holds(mid) {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    0.5 * (lo + hi)
}

/// Two pads of friction μ squeezing at F each carry a box of mass m when 2μF ≥ m·(g + a), with
/// a the largest upward acceleration of the lift (`lift_height·π²/(2·lift_time²)`, about
/// 2 m/s²). The shake turns the box about its own centre (the tool centre), which adds no
/// tangential load at the pads: turning about the closing axis keeps gravity in the pads' plane,
/// and turning across it tilts gravity out of that plane, which only lowers the tangential
/// share. So the verdict must flip at m·(g + a)/(2μ), within 10 %: with the load static (a slow
/// lift, no shake) and in the default trial, for two frictions and three weights.
#[test]
fn the_verdict_flips_at_the_squeeze_force_that_carries_the_weight() {
    let half = 0.025;
    let object = cuboid(Vec3::splat(half));
    let volume = (2.0 * half).powi(3);
    let mut off = Vec::new();
    for (friction, weight_force) in [(0.5, 4.0), (1.0, 8.0), (0.5, 10.0)] {
        // The density that makes `weight_force` newtons the squeeze that just carries the
        // box's weight.
        let mass = 2.0 * friction * weight_force / 9.81;
        let base = TrialConfig {
            friction,
            object_density: mass / volume,
            ..TrialConfig::default()
        };
        let static_load = TrialConfig {
            lift_time: 5.0,
            shake_angle: 0.0,
            ..base
        };
        for (name, config) in [("static", static_load), ("default trial", base)] {
            let lift = config.lift_height * std::f32::consts::PI.powi(2)
                / (2.0 * config.lift_time.powi(2));
            let derived = mass * (9.81 + lift) / (2.0 * friction);
            let flip = flip_force(&object, &config, 0.5 * derived, 2.0 * derived);
            let ratio = flip / derived;
            println!(
                "μ {friction}, m {mass:.3} kg, {name}: derived {derived:.2} N, flips at {flip:.2} N ({:+.1} %)",
                100.0 * (ratio - 1.0)
            );
            if !(0.9..=1.1).contains(&ratio) {
                off.push(format!(
                    "μ {friction}, m {mass:.3} kg, {name}: flips at {flip:.2} N, derived {derived:.2} N"
                ));
            }
        }
    }
    assert!(off.is_empty(), "{off:#?}");
}

/// A box of random size and a top-down grasp of it, off centre and turned by up to 0.6 rad.
fn random_box_grasp(rng: &mut Rng) -> (GraspObject, Pose, String) {
    let half = Vec3::new(
        rng.uniform(0.01, 0.035),
        rng.uniform(0.01, 0.06),
        rng.uniform(0.01, 0.06),
    );
    let object = cuboid(half);
    let at = Vec3::new(
        rng.uniform(-0.03, 0.03),
        rng.uniform(-0.05, 0.05),
        rng.uniform(-0.04, 0.04),
    );
    let tcp = perturb(&top_grasp(at).pose().unwrap(), 0.0, 0.6, rng);
    (object, tcp, format!("half {half}, at {at}"))
}

/// Stopping a trial once it has failed saves steps and never changes a verdict: random grasps
/// (some holding, some slipping, some missing) on boxes of random sizes and weights.
#[test]
fn early_stopped_trials_give_the_full_trials_verdicts() {
    let g = gripper();
    let mut rng = Rng::new(11);
    let (mut held, mut failed, mut saved) = (0, 0, 0);
    for _ in 0..96 {
        let (object, tcp, case) = random_box_grasp(&mut rng);
        let full = TrialConfig {
            object_density: rng.uniform(100.0, 3000.0),
            early_stop: false,
            ..TrialConfig::default()
        };
        let early = TrialConfig {
            early_stop: true,
            ..full
        };
        let a = run_trial(&g, &object, &tcp, &full);
        let b = run_trial(&g, &object, &tcp, &early);
        assert_eq!(a.held, b.held, "{case}: {a:?} vs {b:?}");
        assert!(b.steps <= a.steps);
        saved += a.steps - b.steps;
        if a.held {
            held += 1;
        } else if !a.collided_open {
            failed += 1;
        }
    }
    println!("{held} held, {failed} failed after closing, {saved} steps saved");
    // Both verdicts occur, and the early stop actually stopped some trials.
    assert!(
        held >= 5 && failed >= 5 && saved > 0,
        "{held} held, {failed} failed, {saved} saved"
    );
}

#[test]
fn the_lift_eases_from_rest_to_rest_within_its_acceleration_bound() {
    let c = TrialConfig::default();
    let steps = (c.lift_time / c.dt).round() as usize;
    assert_eq!(c.lift_offset(0, steps), 0.0);
    assert!((c.lift_offset(steps, steps) - c.lift_height).abs() < 1e-6);
    let bound = c.lift_height * std::f32::consts::PI.powi(2) / (2.0 * c.lift_time.powi(2));
    for k in 1..steps {
        let a = (c.lift_offset(k + 1, steps) - 2.0 * c.lift_offset(k, steps)
            + c.lift_offset(k - 1, steps))
            / (c.dt * c.dt);
        assert!(a.abs() <= bound * 1.01, "step {k}: {a} m/s² over {bound}");
    }
}

/// The default trial skips the fingers' free travel, ends the close phase once the pads have
/// settled and steps at 120 Hz; the reference trial does none of that. On random grasps of
/// random boxes (holding, slipping, missing) they agree on nearly every verdict.
#[test]
fn the_default_trial_gives_the_reference_trials_verdicts() {
    let g = gripper();
    let mut rng = Rng::new(5);
    let (mut agree, mut held, mut failed, mut steps, mut steps_reference) = (0, 0, 0, 0, 0);
    const GRASPS: usize = 48;
    for _ in 0..GRASPS {
        let (object, tcp, _) = random_box_grasp(&mut rng);
        let density = rng.uniform(100.0, 3000.0);
        let reference = TrialConfig {
            object_density: density,
            ..TrialConfig::reference()
        };
        let fast = TrialConfig {
            object_density: density,
            ..TrialConfig::default()
        };
        let a = run_trial(&g, &object, &tcp, &reference);
        let b = run_trial(&g, &object, &tcp, &fast);
        agree += usize::from(a.held == b.held);
        held += usize::from(a.held);
        failed += usize::from(!a.held && !a.collided_open);
        steps += b.steps;
        steps_reference += a.steps;
    }
    println!(
        "{agree}/{GRASPS} verdicts agree ({held} held, {failed} failed after closing); \
         {steps} steps against {steps_reference}"
    );
    assert!(held >= 5 && failed >= 5, "{held} held, {failed} failed");
    assert!(agree >= GRASPS - 2, "{agree}/{GRASPS} verdicts agree");
    assert!(
        2 * steps < steps_reference,
        "{steps} steps against {steps_reference}"
    );
}

#[test]
fn free_travel_stops_the_fingers_a_margin_short_of_the_object() {
    let g = gripper();
    let object = cuboid(Vec3::new(0.025, 0.025, 0.025));
    let palm = g.palm_pose(&top_grasp(Vec3::ZERO).pose().unwrap());
    // Fingers open at 4 cm from the centre line meet the faces at 2.5 cm.
    let travel = g.free_travel(&palm, object.shape.as_ref(), 0.002);
    assert!((travel - 0.013).abs() < 2e-4, "{travel}");
    // Off centre by 1 cm towards one finger: that finger meets it first, after 0.5 cm.
    let off = g.palm_pose(&top_grasp(Vec3::new(-0.01, 0.0, 0.0)).pose().unwrap());
    let travel = g.free_travel(&off, object.shape.as_ref(), 0.002);
    assert!((travel - 0.003).abs() < 2e-4, "{travel}");
    // Nothing between the fingers: they may close all the way, less the margin.
    let away = g.palm_pose(&top_grasp(Vec3::new(0.0, 0.2, 0.0)).pose().unwrap());
    let travel = g.free_travel(&away, object.shape.as_ref(), 0.002);
    assert!((travel - 0.038).abs() < 1e-4, "{travel}");
}
