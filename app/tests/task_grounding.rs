//! A task run grounded through the providers end to end: a loopback server
//! that answers like an OpenAI-compatible VLM (a good answer drives the
//! task; a 500, a malformed answer, a box outside the image hold it and
//! nothing moves), a saved answer replayed (`file`), a keypoint out of the
//! arm's reach refused, the answer recorded with the episode; and the
//! reach-and-lift by a tiny trained MARC policy (`--policy`).

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::io::{BufRead, BufReader, Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

use devices::sim::{CameraConfig, CameraMount};
use dexstudio::cli::task::{GroundingKind, TaskRunArgs, run_tasks, table};
use dexstudio::grounding::{Answer, ApiKey, RetryPolicy, VlmConfig, VlmGrounding};
use dexstudio::task::policy::policy_reach;
use dexstudio::task::run::GROUNDING_RECORD;
use dexstudio::task::scene::{TaskScene, TaskWorld, world_truth_keypoints};
use dexstudio::task::{EpisodeConfig, SessionOptions, TaskGrounding, TaskRun, TaskSpec};
use nalgebra::{Point3, Vector3};
use recorder::EpisodeReader;
use recorder::schema::{topic, v1};

const KEY: &str = "sk-task-test-5e4d3c2b1a-never-shown";

/// A loopback server answering every request with `reply(n)` (n counts
/// from 0): a status and a body.
struct MockServer {
    addr: SocketAddr,
    requests: Arc<AtomicUsize>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

type Reply = Arc<dyn Fn(usize) -> (u16, String) + Send + Sync>;

/// A 200 chat completion whose message content is `content`.
fn completion(content: &str) -> String {
    serde_json::json!({
        "id": "chatcmpl-1",
        "object": "chat.completion",
        "model": "mock-vl-1",
        "choices": [{
            "index": 0,
            "message": { "role": "assistant", "content": content },
            "finish_reason": "stop",
        }],
    })
    .to_string()
}

impl MockServer {
    fn start(reply: Reply) -> Self {
        let listener = TcpListener::bind("127.0.0.1:0").unwrap();
        listener.set_nonblocking(true).unwrap();
        let addr = listener.local_addr().unwrap();
        let requests = Arc::new(AtomicUsize::new(0));
        let stop = Arc::new(AtomicBool::new(false));
        let thread = {
            let (requests, stop) = (requests.clone(), stop.clone());
            std::thread::spawn(move || {
                while !stop.load(Ordering::SeqCst) {
                    match listener.accept() {
                        Ok((stream, _)) => {
                            let n = requests.fetch_add(1, Ordering::SeqCst);
                            serve(stream, reply(n));
                        }
                        Err(_) => std::thread::sleep(Duration::from_millis(2)),
                    }
                }
            })
        };
        Self {
            addr,
            requests,
            stop,
            thread: Some(thread),
        }
    }

    fn url(&self) -> String {
        format!("http://{}/v1", self.addr)
    }

    fn requests(&self) -> usize {
        self.requests.load(Ordering::SeqCst)
    }
}

impl Drop for MockServer {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn serve(stream: TcpStream, (status, body): (u16, String)) {
    stream.set_nonblocking(false).unwrap();
    stream
        .set_read_timeout(Some(Duration::from_secs(5)))
        .unwrap();
    let mut reader = BufReader::new(stream.try_clone().unwrap());
    let mut content_length = 0usize;
    loop {
        let mut line = String::new();
        if reader.read_line(&mut line).unwrap_or(0) == 0 {
            return;
        }
        if let Some(v) = line.to_ascii_lowercase().strip_prefix("content-length:") {
            content_length = v.trim().parse().unwrap();
        }
        if line == "\r\n" {
            break;
        }
    }
    let mut request = vec![0u8; content_length];
    reader.read_exact(&mut request).unwrap();
    // Latency, as a real endpoint has.
    std::thread::sleep(Duration::from_millis(50));
    let reason = if status == 200 { "OK" } else { "Error" };
    let mut out = stream;
    let _ = write!(
        out,
        "HTTP/1.1 {status} {reason}\r\nContent-Type: application/json\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}",
        body.len()
    );
    let _ = out.flush();
}

fn vlm(server: &MockServer, attempts: u32) -> TaskGrounding {
    let mut config = VlmConfig::new(server.url(), "mock-vl");
    config.retry = RetryPolicy {
        connect_timeout: Duration::from_secs(2),
        request_timeout: Duration::from_secs(10),
        max_attempts: attempts,
        backoff_initial: Duration::from_millis(20),
        backoff_max: Duration::from_millis(40),
    };
    TaskGrounding::Vlm(Box::new(
        VlmGrounding::with_api_key(config, Some(ApiKey::new(KEY))).unwrap(),
    ))
}

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("dexstudio-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn inspire() -> retarget::Hand {
    retarget::bundled::find("inspire").unwrap().load().unwrap()
}

const SCENE: u64 = 3;

fn config(record: Option<&Path>) -> EpisodeConfig<'_> {
    EpisodeConfig {
        record,
        ..EpisodeConfig::scripted(SCENE, 20.0)
    }
}

/// The world truth of the scene the run draws (the test's oracle), and the
/// pixel the scene camera sees each keypoint at.
fn truth(spec: &TaskSpec) -> Vec<(String, Point3<f64>, [f64; 2])> {
    let scene = TaskScene::draw(spec, SCENE).unwrap();
    let world = TaskWorld::build(&inspire(), &scene, SCENE).unwrap();
    let cam = CameraConfig::scene(None);
    let CameraMount::Fixed(world_from_camera) = cam.mount else {
        panic!("the scene camera is fixed");
    };
    let k = cam.intrinsics();
    world_truth_keypoints(spec, &world)
        .unwrap()
        .into_iter()
        .map(|(label, p)| {
            let c = world_from_camera.inverse() * Point3::from(p);
            let uv = [k.fx * c.x / c.z + k.cx, k.fy * c.y / c.z + k.cy];
            (label, Point3::from(p), uv)
        })
        .collect()
}

/// An answer in the paper's shape: a box of ±`half` px around each pixel.
fn boxes(points: &[(String, Point3<f64>, [f64; 2])], half: f64) -> String {
    let items: Vec<String> = points
        .iter()
        .map(|(l, _, [u, v])| {
            format!(
                "  {{\"point\": [{:.0}, {:.0}, {:.0}, {:.0}], \"label\": \"{l}\", \"type\": \"bounding_mask\"}}",
                u - half,
                v - half,
                u + half,
                v + half
            )
        })
        .collect();
    format!(
        "Here are the detections:\n```json\n[\n{}\n]\n```",
        items.join(",\n")
    )
}

fn recorded_phases(path: &Path) -> Vec<(String, String, String)> {
    let mut r = EpisodeReader::open(path).unwrap();
    r.read_topic::<v1::TaskPhase>(topic::PHASE)
        .unwrap()
        .into_iter()
        .map(|(_, p)| (p.from, p.phase, p.cause))
        .collect()
}

/// A run that held: nothing moved, the one transition is to `held` with
/// the reason, every phase failed with it.
fn assert_held(run: &TaskRun, needle: &str) -> String {
    let held = run
        .held
        .clone()
        .unwrap_or_else(|| panic!("not held: {run:#?}"));
    assert!(held.contains(needle), "{held}");
    assert!(!held.contains(KEY), "the key in the reason: {held}");
    assert!(!run.success);
    assert!(run.machine.starts_with("held: "), "{}", run.machine);
    assert_eq!(run.transitions.len(), 1);
    assert_eq!(
        (
            run.transitions[0].from.as_str(),
            run.transitions[0].to.as_str()
        ),
        ("start", "held")
    );
    assert_eq!(run.transitions[0].cause, held);
    assert!(
        run.phases
            .iter()
            .all(|p| !p.success && p.reason.contains(needle))
    );
    assert!(run.ee_travel_m < 1e-6, "moved {} m", run.ee_travel_m);
    held
}

#[test]
fn a_good_vlm_answer_grounds_the_task_and_drives_the_machine_and_is_recorded() {
    let spec = TaskSpec::load("starfruit-basket").unwrap();
    let points = truth(&spec);
    let content = boxes(&points, 6.0);
    let body = completion(&content);
    let server = MockServer::start(Arc::new(move |_| (200, body.clone())));
    let dir = temp_dir("task-vlm-good");
    let path = dir.join("vlm.mcap");
    let mut provider = vlm(&server, 2);
    let run = dexstudio::task::run_episode_with(
        &spec,
        &inspire(),
        &config(Some(&path)),
        &mut provider,
        SessionOptions::default(),
    )
    .unwrap();
    assert_eq!(server.requests(), 1);
    assert!(run.held.is_none(), "{:?}", run.held);
    assert_eq!(run.grounding, "vlm");
    let answer = run.answer.clone().unwrap();
    assert_eq!(answer.raw, content);
    assert_eq!(answer.model.as_deref(), Some("mock-vl-1"));
    // Each keypoint deprojected through the rendered depth lands on what
    // the camera sees at the box's centre: within 3 cm of the truth.
    for (label, p, _) in &points {
        let got = answer.point_in_world(label).unwrap();
        assert!((got - p).norm() < 0.03, "{label}: {got} vs {p}");
    }
    assert_eq!(run.transitions[0].to, "reach_lift");
    assert_eq!(run.transitions[0].cause, "task started");
    assert!(
        run.ee_travel_m > 0.05,
        "the arm moved {} m",
        run.ee_travel_m
    );
    // The answer used travels with the episode.
    let r = EpisodeReader::open(&path).unwrap();
    let g = r.metadata(GROUNDING_RECORD).expect("the grounding record");
    assert_eq!(g["provider"], "vlm");
    assert_eq!(g["model"], "mock-vl-1");
    assert!(!g.contains_key("error"));
    let recorded = Answer::from_json(&g["answer"]).unwrap();
    assert_eq!(recorded, answer);
    let text = std::fs::read(&path).unwrap();
    assert!(
        !text.windows(KEY.len()).any(|w| w == KEY.as_bytes()),
        "the key is in the recording"
    );
    assert_eq!(recorded_phases(&path)[0].1, "reach_lift");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_vlm_that_answers_500_holds_the_task_and_nothing_moves() {
    let spec = TaskSpec::load("starfruit-basket").unwrap();
    let server = MockServer::start(Arc::new(|_| {
        (500, r#"{"error": {"message": "overloaded"}}"#.into())
    }));
    let dir = temp_dir("task-vlm-500");
    let path = dir.join("held.mcap");
    let run = dexstudio::task::run_episode_with(
        &spec,
        &inspire(),
        &config(Some(&path)),
        &mut vlm(&server, 2),
        SessionOptions::default(),
    )
    .unwrap();
    assert_eq!(server.requests(), 2, "retried once");
    let held = assert_held(&run, "HTTP 500");
    assert!(held.contains("overloaded"), "{held}");
    assert!(run.answer.is_none());
    // Recorded: the hold on /task/phase with its reason, the error with
    // the episode, the verdict.
    let phases = recorded_phases(&path);
    assert_eq!(phases.len(), 1, "{phases:?}");
    assert_eq!(
        (phases[0].0.as_str(), phases[0].1.as_str()),
        ("start", "held")
    );
    assert_eq!(phases[0].2, held);
    let mut r = EpisodeReader::open(&path).unwrap();
    let g = r.metadata(GROUNDING_RECORD).unwrap().clone();
    assert_eq!(g["error"], held);
    assert!(!g.contains_key("answer"));
    let meta = r.meta().unwrap();
    assert!(!meta.verdict.unwrap().success);
    let ee = r
        .read_topic::<v1::EndEffector>(topic::END_EFFECTOR)
        .unwrap();
    assert!(ee.len() >= 10, "the held second is recorded");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_malformed_answer_or_a_box_outside_the_image_holds_the_task() {
    let spec = TaskSpec::load("starfruit-basket").unwrap();
    let malformed = completion("I can see a star fruit on the left and a basket.");
    let server = MockServer::start(Arc::new(move |_| (200, malformed.clone())));
    let run = dexstudio::task::run_episode_with(
        &spec,
        &inspire(),
        &config(None),
        &mut vlm(&server, 3),
        SessionOptions::default(),
    )
    .unwrap();
    assert_eq!(server.requests(), 1, "an invalid answer is final");
    assert_held(&run, "invalid answer");
    let mut points = truth(&spec);
    points[1].2[0] = 330.0; // the basket's box reaches past u = 320
    let outside = completion(&boxes(&points, 8.0));
    let server = MockServer::start(Arc::new(move |_| (200, outside.clone())));
    let run = dexstudio::task::run_episode_with(
        &spec,
        &inspire(),
        &config(None),
        &mut vlm(&server, 3),
        SessionOptions::default(),
    )
    .unwrap();
    assert_held(&run, "outside the 320×240 image");
}

#[test]
fn a_saved_answer_replays_the_episode_and_one_out_of_reach_holds_it() {
    let spec = TaskSpec::load("starfruit-basket").unwrap();
    let dir = temp_dir("task-file");
    let path = dir.join("sim.mcap");
    let sim = dexstudio::task::run_episode(&spec, &inspire(), &config(Some(&path))).unwrap();
    assert_eq!(sim.grounding, "sim");
    let r = EpisodeReader::open(&path).unwrap();
    let saved = dir.join("answer.json");
    std::fs::write(&saved, &r.metadata(GROUNDING_RECORD).unwrap()["answer"]).unwrap();
    let again = dexstudio::task::run_episode_with(
        &spec,
        &inspire(),
        &config(None),
        &mut TaskGrounding::file(&saved),
        SessionOptions::default(),
    )
    .unwrap();
    assert_eq!(again.grounding, "file");
    assert_eq!(again.keypoints, sim.keypoints);
    let times = |r: &TaskRun| {
        r.transitions
            .iter()
            .map(|t| (t.to.clone(), t.t_s))
            .collect::<Vec<_>>()
    };
    assert_eq!(times(&again), times(&sim));
    // The same answer with the star fruit moved 0.5 m toward the far edge.
    let mut far = again.answer.clone().unwrap();
    far.provider = "vlm".into();
    far.keypoints[0].point_in_world += Vector3::new(0.5, 0.0, 0.0);
    let far_path = dir.join("far.json");
    std::fs::write(&far_path, far.to_json().unwrap()).unwrap();
    let run = dexstudio::task::run_episode_with(
        &spec,
        &inspire(),
        &config(None),
        &mut TaskGrounding::file(&far_path),
        SessionOptions::default(),
    )
    .unwrap();
    assert_held(&run, "out of the arm's reach");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_cli_prints_a_held_task_in_its_table() {
    let server = MockServer::start(Arc::new(|_| (503, "busy".into())));
    let args = TaskRunArgs {
        task: "starfruit-basket".into(),
        hand: "inspire".into(),
        policy: None,
        grounding: GroundingKind::Vlm,
        grounding_file: None,
        vlm_url: Some(server.url()),
        vlm_model: Some("mock-vl".into()),
        vlm_key_env: "DEXSTUDIO_TEST_TASK_KEY_UNSET".into(),
        episodes: 1,
        scene_seed: SCENE,
        record: None,
        json: false,
        rate_hz: 20.0,
        control: None,
        lab: None,
    };
    let mut lines = Vec::new();
    let report = run_tasks(&args, |run| {
        lines.push(dexstudio::cli::task::episode_line(run));
    })
    .unwrap();
    assert_eq!(report.held, 1);
    assert_eq!(report.successes, 0);
    assert!(lines[0].contains("held, nothing moved") && lines[0].contains("HTTP 503"));
    let t = table(&report);
    assert!(t.contains("grounding vlm"), "{t}");
    let row = |name: &str| t.lines().find(|l| l.starts_with(name)).unwrap_or("");
    assert!(row("overall").ends_with(" 0/1"), "{t}");
    assert!(
        row("held").contains(" 1/1 (grounding failed: nothing moved)"),
        "{t}"
    );
}

/// A `tiny` MARC policy of the inspire hand, trained a few steps on
/// synthetic demonstrations (it has learnt nothing).
fn tiny_policy(dir: &Path) -> PathBuf {
    use control::policy::train::Trainer;
    use control::policy::{Checkpoint, Demo, PolicyConfig, PolicyDataset, Variant};
    let cfg = PolicyConfig::tiny();
    let demos = vec![
        Demo::synthetic(&cfg, "a", 24, 1),
        Demo::synthetic(&cfg, "b", 24, 2),
    ];
    let mut t = Trainer::new(
        cfg,
        Variant::Marc,
        PolicyDataset::new(demos).unwrap(),
        Vec::new(),
        7,
    )
    .unwrap();
    let mut loss = 0.0;
    for _ in 0..5 {
        loss = t.step().unwrap();
    }
    let meta = t.meta(
        vec!["inspire".into()],
        vec!["a".into(), "b".into()],
        "test",
        loss,
        None,
    );
    let path = dir.join("tiny.safetensors");
    Checkpoint::save(&path, &meta, &t.tensors().unwrap()).unwrap();
    path
}

#[test]
fn a_policy_drives_the_reach_and_the_transitions_are_recorded() {
    let dir = temp_dir("task-policy");
    let checkpoint = tiny_policy(&dir);
    let policy = Arc::new(control::policy::Policy::load(&checkpoint).unwrap());
    // Another hand: a clear error before anything runs.
    let e = dexstudio::task::policy::check_policy_hand(&policy, "wuji").unwrap_err();
    assert!(
        e.to_string().contains("trained on inspire, not on wuji"),
        "{e}"
    );
    // The star fruit task with a 3 s reach (an untrained policy will not
    // lift: the reach times out).
    let text = dexstudio::task::spec::BUNDLED
        .iter()
        .find(|(n, _)| *n == "starfruit-basket")
        .unwrap()
        .1
        .replacen("timeout_s = 10.0", "timeout_s = 3.0", 1);
    let task_path = dir.join("starfruit-short.toml");
    std::fs::write(&task_path, text).unwrap();
    let spec = TaskSpec::load(task_path.to_str().unwrap()).unwrap();
    assert_eq!(*spec.phases[0].timeout_s.get_ref(), 3.0);
    let make = |world: &TaskWorld, object: usize| {
        policy_reach(&policy, "tiny", world, object, 20.0, true, SCENE)
    };
    let path = dir.join("policy.mcap");
    let run = dexstudio::task::run_episode_with(
        &spec,
        &inspire(),
        &EpisodeConfig {
            policy: Some(&make),
            ..config(Some(&path))
        },
        &mut TaskGrounding::sim(),
        SessionOptions {
            cameras: dexstudio::session::sim::Cameras::Synchronous,
            paced: false,
        },
    )
    .unwrap();
    assert!(run.reach_by_policy);
    assert!(run.held.is_none());
    assert_eq!(run.transitions[0].to, "reach_lift");
    let phases = recorded_phases(&path);
    assert_eq!(
        phases[0],
        ("start".into(), "reach_lift".into(), "task started".into())
    );
    assert!(phases.len() >= 2, "{phases:?}");
    assert_eq!(phases[1].0, "reach_lift");
    // The policy drove the reach: its chunks were adopted while the reach
    // phase ran, and the arm followed them.
    let mut r = EpisodeReader::open(&path).unwrap();
    let chunks = r
        .read_topic::<v1::PolicyChunk>(topic::POLICY_CHUNK)
        .unwrap();
    assert!(!chunks.is_empty(), "no policy chunk recorded");
    let reach_end_ns = r
        .read_topic::<v1::TaskPhase>(topic::PHASE)
        .unwrap()
        .get(1)
        .map(|(t, _)| *t)
        .unwrap();
    assert!(chunks.iter().all(|(t, _)| *t <= reach_end_ns));
    assert!(run.ee_travel_m > 0.0);
    let _ = std::fs::remove_dir_all(&dir);
}
