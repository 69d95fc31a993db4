//! The names of FactorWorld's tasks: the seven targets and the eighteen pool tasks, each in
//! the paper's order. What each task is lives in its file under [`super::tasks`].

/// The seven target tasks of the paper.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum TaskKind {
    /// Pull a drawer open by its handle.
    DrawerOpen,
    /// Push a lock lever on a door down.
    DoorLock,
    /// Push a lowered lock lever back up, sideways.
    DoorUnlock,
    /// Drag a puck on a slide back towards the robot.
    PlateSlideBack,
    /// Pull a hinged door open by its handle.
    DoorOpen,
    /// Lift a lever from horizontal to vertical.
    LeverPull,
    /// Press a button that sits behind a wall.
    ButtonPressWall,
    /// One of the multi-task pool's tasks.
    Pool(PoolTask),
}

impl TaskKind {
    /// Every target task, in the paper's order.
    pub const ALL: [TaskKind; 7] = [
        TaskKind::DrawerOpen,
        TaskKind::DoorLock,
        TaskKind::DoorUnlock,
        TaskKind::PlateSlideBack,
        TaskKind::DoorOpen,
        TaskKind::LeverPull,
        TaskKind::ButtonPressWall,
    ];
}

/// The tasks of the paper's multi-task pool.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PoolTask {
    /// Move the hand to a point in the air.
    Reach,
    /// Move a free puck to a goal on the table.
    Push,
    /// Pick a free cube up and hold it at a goal in the air.
    PickPlace,
    /// Move a free cube to the place of the hole.
    SweepInto,
    /// Put a free ball into a hoop.
    Basketball,
    /// Lift a free cube out of a pit to a point in the air.
    PickOutOfHole,
    /// Drive a nail into its box with a free hammer.
    Hammer,
    /// Insert a free peg sideways into a hole in a box.
    PegInsertSide,
    /// Push an open drawer closed.
    DrawerClose,
    /// Press a button (no wall).
    ButtonPress,
    /// Swing an open door closed.
    DoorClose,
    /// Push a puck on slides away from the robot.
    PlateSlide,
    /// Push a puck on slides sideways.
    PlateSlideSide,
    /// Press a sideways handle down.
    HandlePressSide,
    /// Pull a pressed handle up.
    HandlePull,
    /// Slide a window open.
    WindowOpen,
    /// Turn a dial half a turn.
    DialTurn,
    /// Turn a faucet arm a quarter turn.
    FaucetOpen,
}

impl PoolTask {
    /// Every pool task, in the paper's order (Meta-World's list that the paper's pool is
    /// drawn from). This is the one list of pool tasks: the registry and the dataset preset
    /// read it.
    pub const ALL: [PoolTask; 18] = [
        PoolTask::Reach,
        PoolTask::Push,
        PoolTask::PickPlace,
        PoolTask::DialTurn,
        PoolTask::DrawerClose,
        PoolTask::ButtonPress,
        PoolTask::PegInsertSide,
        PoolTask::WindowOpen,
        PoolTask::SweepInto,
        PoolTask::Basketball,
        PoolTask::DoorClose,
        PoolTask::FaucetOpen,
        PoolTask::Hammer,
        PoolTask::HandlePressSide,
        PoolTask::PickOutOfHole,
        PoolTask::PlateSlide,
        PoolTask::PlateSlideSide,
        PoolTask::HandlePull,
    ];
}
