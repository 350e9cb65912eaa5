//! Several controlled cars and the race director, on the simulation clock: the grid and the
//! ids, each car's estimate (its own id, the others in its obstacles), contacts per pair, the
//! hold before the lights, and the director's laps, finishing order and penalties, driven by
//! a simple line follower in the test (no sockets, no sleeps).

use racecars_model::CarParams;
use racecars_protocol::Command;
use racecars_simulator::config::ObstacleConfig;
use racecars_simulator::race::Phase;
use racecars_simulator::{RaceDirector, SimConfig, World};

mod common;
use common::{cmd, track};

/// A line follower for the tests: steer to the point 0.25 m ahead on the centre line shifted
/// by `offset`, at duty `duty`.
fn follow(w: &World, k: usize, offset: f64, duty: f64) -> Command {
    let tr = w.track();
    let c = w.car_state(k);
    let (s, _) = w.car_k_on_track(k);
    let ahead = s + 0.25;
    let p = tr.position(ahead) + tr.normal(ahead) * offset;
    let want = (p.y - c.y).atan2(p.x - c.x);
    let err = (want - c.yaw + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI)
        - std::f64::consts::PI;
    cmd((2.0 * err).clamp(-0.35, 0.35), duty)
}

/// One 10 ms step of the race: each (car, offset, duty) of `drivers` follows its line and
/// commands (so the director sees its VCU up), then the plant steps under the director's eye.
fn tick(w: &mut World, d: &mut RaceDirector, drivers: &[(usize, f64, f64)]) {
    for &(k, offset, duty) in drivers {
        let c = follow(w, k, offset, duty);
        w.command_car(k, &c);
        d.on_command(k);
    }
    let t = w.time() + 0.01;
    while w.time() + 0.5e-3 <= t {
        w.step();
        d.update(w);
    }
}

fn three_cars(cfg: &SimConfig) -> World {
    let cars = vec![CarParams::orca(); 3];
    World::with_cars(&cars, track(), cfg, None).expect("world")
}

#[test]
fn the_grid_places_cars_behind_car_0_on_alternate_sides_with_ids_before_the_obstacles() {
    let mut cfg = SimConfig::default();
    cfg.obstacles.push(ObstacleConfig {
        s_m: 4.0,
        ..ObstacleConfig::default()
    });
    let w = three_cars(&cfg);
    let len = w.track().length();
    assert_eq!(w.car_count(), 3);
    for k in 0..3 {
        let (s, off) = w.car_k_on_track(k);
        let behind = (0.0 - s).rem_euclid(len);
        assert!(
            (behind - k as f64 * cfg.race.grid_spacing_m).abs() < 1e-3,
            "car {k} at s = {s}"
        );
        let want = match k {
            0 => 0.0,
            1 => cfg.race.grid_offset_m,
            _ => -cfg.race.grid_offset_m,
        };
        assert!((off - want).abs() < 1e-3, "car {k} offset {off}");
    }
    let truth = w.truth();
    let ids: Vec<u32> = truth.cars.iter().map(|c| c.id).collect();
    assert_eq!(ids, vec![0, 1, 2, 3], "cars 0..N-1, then the obstacle");
}

#[test]
fn each_car_gets_its_own_estimate_with_every_other_car_in_its_obstacles() {
    let mut cfg = SimConfig::default();
    cfg.obstacles.push(ObstacleConfig {
        s_m: 4.0,
        ..ObstacleConfig::default()
    });
    let mut w = three_cars(&cfg);
    w.advance_to(0.005);
    let mut seen = Vec::new();
    while let Some(e) = w.pop_estimate() {
        let mut others: Vec<u32> = e.obstacles.iter().map(|o| o.id).collect();
        others.sort_unstable();
        let want: Vec<u32> = (0..4).filter(|&i| i != e.car_id).collect();
        assert_eq!(others, want, "car {}'s obstacles", e.car_id);
        let c = w.car_state(e.car_id as usize);
        assert!((e.pose.x - c.x).abs() < 1e-9 && (e.pose.y - c.y).abs() < 1e-9);
        seen.push(e.car_id);
    }
    seen.sort_unstable();
    assert_eq!(seen, vec![0, 1, 2], "one estimate per car per frame");
}

#[test]
fn a_contact_between_two_controlled_cars_is_counted_once_per_pair_and_per_car() {
    let mut cfg = SimConfig::default();
    // Grid places 2 cm apart, on the same side: the bodies (6 cm long) overlap at once.
    cfg.race.grid_spacing_m = 0.02;
    cfg.race.grid_offset_m = 0.0;
    let cars = vec![CarParams::orca(); 2];
    let mut w = World::with_cars(&cars, track(), &cfg, None).expect("world");
    w.advance_to(0.5);
    let pairs = w.pair_contacts();
    assert_eq!(pairs.len(), 1, "{pairs:?}");
    assert_eq!((pairs[0].a, pairs[0].b, pairs[0].contacts), (0, 1, 1));
    assert!(w.touching(0, 1));
    assert_eq!(w.car_stats(0).collisions, 1);
    assert_eq!(w.car_stats(1).collisions, 1);
    assert_eq!(w.car_stats(0).min_gap_m, Some(0.0));
}

#[test]
fn cars_are_held_until_every_car_has_commanded_and_the_lights_are_out() {
    let cfg = SimConfig::default();
    let mut w = three_cars(&cfg);
    let mut d = RaceDirector::new(&cfg.race, 1, &mut w);
    let step = |w: &mut World, d: &mut RaceDirector, t_end: f64, who: &[usize]| {
        let drivers: Vec<(usize, f64, f64)> = who.iter().map(|&k| (k, 0.0, 1.0)).collect();
        while w.time() < t_end - 1e-9 {
            tick(w, d, &drivers);
        }
    };
    // Two of three VCUs up: still on the grid, nobody moves at full throttle.
    step(&mut w, &mut d, 2.0, &[0, 1]);
    assert_eq!(d.phase(), Phase::Grid);
    for k in 0..3 {
        assert!(w.car_state(k).vx.abs() < 1e-9, "car {k} held");
    }
    // The third: the lights go out lights_s later and every car drives.
    step(&mut w, &mut d, 2.0 + cfg.race.lights_s - 0.05, &[0, 1, 2]);
    assert!(matches!(d.phase(), Phase::Lights { .. }), "{:?}", d.phase());
    assert!(w.car_state(0).vx.abs() < 1e-9);
    step(&mut w, &mut d, 3.5 + cfg.race.lights_s, &[0, 1, 2]);
    assert_eq!(d.phase(), Phase::Racing);
    for k in 0..3 {
        assert!(w.car_state(k).vx > 0.5, "car {k} released");
    }
    let r = d.result(&w);
    let lights = r.lights_out_s.expect("lights out");
    assert!(
        (lights - (2.0 + cfg.race.lights_s)).abs() < 0.02,
        "{lights}"
    );
}

/// Two cars, the one behind faster: it passes (one overtake each way of the count), both
/// finish, and the order is by laps then time.
#[test]
fn the_director_counts_laps_overtakes_and_orders_the_finish() {
    let mut cfg = SimConfig::default();
    cfg.race.lights_s = 0.0;
    cfg.race.grid_spacing_m = 0.3;
    let cars = vec![CarParams::orca(); 2];
    let mut w = World::with_cars(&cars, track(), &cfg, None).expect("world");
    let mut d = RaceDirector::new(&cfg.race, 2, &mut w);
    // Car 0 slow on the centre line, car 1 fast on a line 7 cm to the right: it passes
    // without touching (the bodies are 3 cm wide).
    while !d.is_finished() && w.time() < 60.0 {
        tick(&mut w, &mut d, &[(0, 0.0, 0.25), (1, 0.07, 0.4)]);
    }
    assert!(d.is_finished(), "the race ends");
    let r = d.result(&w);
    assert_eq!(r.cars[0].id, 1, "the fast car wins: {r:?}");
    assert_eq!(r.cars[0].finish_position, 1);
    assert_eq!(r.cars[0].laps.len(), 2);
    assert!(r.cars[0].overtakes >= 1, "{r:?}");
    assert_eq!(
        r.cars.iter().map(|c| c.overtakes).sum::<u32>(),
        r.cars.iter().map(|c| c.overtaken).sum::<u32>()
    );
    assert!(r.cars.iter().all(|c| c.finished));
    // Lap 1 is from the lights; the laps add up to the race time.
    for c in &r.cars {
        let sum: f64 = c.laps.iter().sum();
        assert!((sum - c.race_time_s.unwrap()).abs() < 1e-9);
    }
    assert_eq!(r.cars[0].contacts, 0, "{r:?}");
    let mut table = Vec::new();
    r.write_table(&mut table).unwrap();
    let table = String::from_utf8(table).unwrap();
    assert!(table.contains("lap times"), "{table}");
}

/// The car behind runs into the one ahead on the same line: the contact is counted for both,
/// caused by the one behind, which gets the penalty.
#[test]
fn a_car_that_runs_into_the_one_ahead_is_penalised() {
    let mut cfg = SimConfig::default();
    cfg.race.lights_s = 0.0;
    cfg.race.grid_spacing_m = 0.3;
    cfg.race.grid_offset_m = 0.0;
    let cars = vec![CarParams::orca(); 2];
    let mut w = World::with_cars(&cars, track(), &cfg, None).expect("world");
    let mut d = RaceDirector::new(&cfg.race, 1, &mut w);
    while w.pair_contacts().is_empty() && w.time() < 10.0 {
        tick(&mut w, &mut d, &[(0, 0.0, 0.15), (1, 0.0, 0.5)]);
    }
    let r = d.result(&w);
    let car = |id: u32| r.cars.iter().find(|c| c.id == id).unwrap();
    assert_eq!(car(1).contacts_caused, 1, "{r:?}");
    assert_eq!(car(1).penalty_s, cfg.race.penalty_per_contact_s);
    assert_eq!((car(0).contacts_caused, car(0).penalty_s), (0, 0.0));
    assert_eq!((car(0).contacts, car(1).contacts), (1, 1));
}
