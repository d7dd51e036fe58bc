//! A sub-plugin's tasks on the `AsyncComputeTaskPool`, each handing back a `T`. Every
//! sub-plugin owns one list (a resource per `T`); whether the plugin is idle is asked of them.

use bevy::prelude::*;
use bevy::tasks::{AsyncComputeTaskPool, Task, futures::check_ready};

/// Tasks in flight that hand back `T`.
#[derive(Resource)]
pub(crate) struct TaskList<T: Send + 'static> {
    tasks: Vec<Task<T>>,
}

impl<T: Send + 'static> Default for TaskList<T> {
    fn default() -> Self {
        TaskList { tasks: Vec::new() }
    }
}

impl<T: Send + 'static> TaskList<T> {
    pub fn spawn(&mut self, work: impl FnOnce() -> T + Send + 'static) {
        self.tasks
            .push(AsyncComputeTaskPool::get().spawn(async move { work() }));
    }

    /// The results of the tasks that have finished, in the order they were spawned.
    pub fn finished(&mut self) -> Vec<T> {
        let mut done = Vec::new();
        self.tasks.retain_mut(|task| match check_ready(task) {
            Some(result) => {
                done.push(result);
                false
            }
            None => true,
        });
        done
    }

    pub fn is_empty(&self) -> bool {
        self.tasks.is_empty()
    }
}

/// Whether the app's list of `T` tasks is empty (or the app has none).
pub(crate) fn none_in<T: Send + 'static>(world: &World) -> bool {
    world
        .get_resource::<TaskList<T>>()
        .is_none_or(TaskList::is_empty)
}
