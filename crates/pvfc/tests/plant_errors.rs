//! The true world against the controller's model (model §13): a scenario's `[plant]` errors
//! change the camera that takes the frames and the arm that moves, not what the controller
//! knows, and their effect is the one the geometry predicts.

use pvfc::control::ControllerKind;
use pvfc::scenario::Scenario;
use pvfc::study::metrics::{position_error, rotation_error};
use pvfc::Error;
use serde_json::Value;

fn paper(values: &[(&str, Value)]) -> Scenario {
    scenario("paper-sim", values)
}

/// An embedded scenario with these fields set.
fn scenario(name: &str, values: &[(&str, Value)]) -> Scenario {
    let s = Scenario::load(name).expect("embedded");
    let values: Vec<(String, Value)> = values
        .iter()
        .map(|(k, v)| (k.to_string(), v.clone()))
        .collect();
    s.with_values(&values).expect("valid values")
}

fn final_error(s: &Scenario, kind: ControllerKind) -> (f64, f64) {
    let setup = s.build().expect("builds");
    let (run, _) = setup.run(kind).expect("runs");
    run.check().expect("complete");
    let last = run.records.last().expect("records");
    (position_error(last), run.integral_cost(s.duration))
}

#[test]
fn an_exact_plant_table_changes_nothing() {
    let nominal = paper(&[("duration", Value::from(0.5))]);
    let exact = paper(&[
        ("duration", Value::from(0.5)),
        (
            "plant.camera_position_error",
            Value::from(vec![0.0, 0.0, 0.0]),
        ),
        ("plant.focal_length_scale", Value::from(1.0)),
        ("plant.mass_scale", Value::from(vec![1.0, 1.0])),
    ]);
    assert!(exact.plant.is_some());
    for kind in [ControllerKind::Passivity, ControllerKind::Rhc] {
        assert_eq!(
            final_error(&nominal, kind),
            final_error(&exact, kind),
            "{kind:?}: an exact [plant] must give the same run bit for bit"
        );
    }
}

#[test]
fn a_camera_offset_offsets_the_final_hand_pose_by_as_much_on_a_six_joint_arm() {
    // The controller believes the target is at g_wc ḡ_co; with the true camera shifted by δ
    // (rotation exact) that is g_wo − δ, so a 6-joint arm rests where g_d⁻¹ g_ho is the pure
    // translation R_woᵀ δ: ‖p_er‖ → ‖δ‖, ‖e_R,r‖ → 0.
    let delta: [f64; 3] = [0.01, -0.005, 0.0];
    let norm = (delta[0] * delta[0] + delta[1] * delta[1]).sqrt();
    let ur5 = |values: &[(&str, Value)]| scenario("ur5-3d", values);
    let run = |s: &Scenario| {
        let (run, _) = s
            .build()
            .expect("builds")
            .run(ControllerKind::Passivity)
            .expect("runs");
        run.check().expect("complete");
        let last = run.records.last().expect("records").clone();
        (position_error(&last), rotation_error(&last))
    };
    let (p0, r0) = run(&ur5(&[]));
    let (p1, r1) = run(&ur5(&[(
        "plant.camera_position_error",
        Value::from(delta.to_vec()),
    )]));
    assert!(
        p0 < 1e-3 && r0 < 1e-3,
        "exact model: final ‖p_er‖ {p0}, ‖e_R,r‖ {r0}"
    );
    assert!(
        (p1 - norm).abs() < 1e-3 && r1 < 2e-3,
        "a {norm} m camera offset: final ‖p_er‖ {p1}, ‖e_R,r‖ {r1}"
    );
}

#[test]
fn the_planar_arm_can_take_up_only_part_of_a_camera_offset() {
    // Two joints cannot move the hand 1 cm sideways at a fixed orientation: the law settles at
    // a compromise between the position and the rotation error, strictly between 0 and ‖δ‖.
    let delta = 0.01;
    let nominal = paper(&[]);
    let offset = paper(&[(
        "plant.camera_position_error",
        Value::from(vec![delta, 0.0, 0.0]),
    )]);
    let (e0, _) = final_error(&nominal, ControllerKind::Passivity);
    let (e1, _) = final_error(&offset, ControllerKind::Passivity);
    assert!(e0 < 1e-3, "exact model: final ‖p_er‖ {e0}");
    assert!(
        e1 > 0.5 * delta && e1 < delta,
        "a {delta} m camera offset: final ‖p_er‖ {e1}"
    );
}

#[test]
fn heavier_links_change_the_motion_but_not_the_goal() {
    // Mass errors make the torque law's model wrong; with the camera exact the passivity law
    // still reaches the goal, along another path.
    let nominal = paper(&[]);
    let heavy = paper(&[("plant.mass_scale", Value::from(vec![1.3, 0.7]))]);
    let (e0, j0) = final_error(&nominal, ControllerKind::Passivity);
    let (e1, j1) = final_error(&heavy, ControllerKind::Passivity);
    assert!(e0 < 1e-3 && e1 < 2e-3, "final ‖p_er‖ {e0}, {e1}");
    assert!(
        (j1 - j0).abs() > 1e-4 * j0,
        "J_I {j0} vs {j1}: the plant changed"
    );
}

#[test]
fn impossible_plant_values_name_the_field() {
    let s = Scenario::load("paper-sim").expect("embedded");
    let field_of = |path: &str, v: Value| match s.with_values(&[(path.into(), v)]) {
        Err(Error::Invalid { field, .. }) => field,
        other => panic!("{path}: expected an error, got {other:?}"),
    };
    assert_eq!(
        field_of("plant.mass_scale", Value::from(vec![1.0])),
        "plant.mass_scale"
    );
    assert_eq!(
        field_of("plant.mass_scale", Value::from(vec![1.0, -0.5])),
        "plant.mass_scale[1]"
    );
    assert_eq!(
        field_of("plant.focal_length_scale", Value::from(0.0)),
        "plant.focal_length_scale"
    );
    assert_eq!(
        field_of(
            "plant.camera_rotation_error",
            Value::from(vec![4.0, 0.0, 0.0])
        ),
        "plant.camera_rotation_error"
    );
    assert_eq!(
        field_of("plant.camera_positon_error", Value::from(1.0)),
        "plant.camera_positon_error"
    );
}
