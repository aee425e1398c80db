//! A panic anywhere in the program e-stops the robot (its own test binary: the panic hook is
//! process-wide).

use std::time::{Duration, Instant};

use pipescout::hw::{OperatorCommand, Robot};
use pipescout::profile::Profile;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_panic_elsewhere_in_the_program_estops_the_robot() {
    let robot = Robot::start_simulated(&Profile::demo(), None)
        .await
        .unwrap();
    let t = Instant::now();
    loop {
        robot.send(OperatorCommand::Heartbeat);
        let s = robot.state().borrow().clone();
        if s.ticks > 3 && s.faults.is_empty() {
            break;
        }
        assert!(t.elapsed() < Duration::from_secs(5));
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    robot.send(OperatorCommand::Drive {
        left_rpm: 40.0,
        right_rpm: 40.0,
    });
    let sim = robot.sim().unwrap().clone();
    while sim.hub_rpm("hub-front").unwrap()[0] < 20.0 {
        robot.send(OperatorCommand::Heartbeat);
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    robot.install_panic_estop();
    let r = std::thread::spawn(|| panic!("deliberate panic in another part of the program")).join();
    assert!(r.is_err());
    assert_eq!(sim.hub_rpm("hub-front").unwrap(), [0.0, 0.0]);
    assert_eq!(sim.hub_rpm("hub-rear").unwrap(), [0.0, 0.0]);
    let t = Instant::now();
    while robot.state().borrow().estop.is_none() {
        assert!(t.elapsed() < Duration::from_secs(2));
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    assert_eq!(
        robot.state().borrow().estop.as_deref(),
        Some("program panicked")
    );
}
