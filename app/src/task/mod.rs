//! Long-horizon tasks (paper Sec. 4.4–4.5): a task file (`spec`) names the
//! objects, goals, prompt card and phases; a scene is drawn and the world
//! built (`scene`), the keypoints grounded (`ground`, through the
//! `crate::grounding` providers), and a deterministic state machine
//! (`machine`) dispatches each phase to a primitive
//! (`primitives`: reach-and-lift, steady-grasp transport, place,
//! β-admittance handover), each a session source, through the one session
//! loop; every phase is judged from world truth (`judge`). `build` makes
//! every phase's primitive and judge before an episode, `policy` a MARC
//! checkpoint the first reach-and-lift; `run` runs one episode (`hold` its source while the task holds, `report`
//! what it did);
//! `dexstudio task run` many (`cli::task`).

pub mod build;
pub mod ground;
mod hold;
pub mod judge;
pub mod machine;
pub mod policy;
pub mod primitives;
pub mod report;
pub mod run;
pub mod scene;
pub mod spec;

pub use ground::TaskGrounding;
pub use machine::{Machine, MachineState, TaskStatus, Transition};
pub use run::{EpisodeConfig, SessionOptions, TaskEpisode, TaskRun, run_episode, run_episode_with};
pub use spec::TaskSpec;
