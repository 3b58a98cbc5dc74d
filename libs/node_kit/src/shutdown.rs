//! SIGINT / SIGTERM → a flag for loops and a channel for async code, so nodes stop
//! cleanly: bags get finalised and RustDDS announces that the participant leaves.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

/// Set once a termination signal arrived.
#[derive(Debug, Clone)]
pub struct Shutdown {
    flag: Arc<AtomicBool>,
    rx: smol::channel::Receiver<()>,
}

impl Shutdown {
    /// Installs the handlers (SIGINT, SIGTERM). A second signal while shutting down exits
    /// at once, as users expect of a second Ctrl-C.
    pub fn install() -> std::io::Result<Self> {
        use signal_hook::consts::{SIGINT, SIGTERM};
        let flag = Arc::new(AtomicBool::new(false));
        let (tx, rx) = smol::channel::bounded(1);
        let mut signals = signal_hook::iterator::Signals::new([SIGINT, SIGTERM])?;
        let f = flag.clone();
        std::thread::Builder::new()
            .name("signals".into())
            .spawn(move || {
                for sig in signals.forever() {
                    if f.swap(true, Ordering::SeqCst) {
                        eprintln!("second signal: exiting now");
                        std::process::exit(128 + sig);
                    }
                    let _ = tx.try_send(());
                }
            })?;
        Ok(Self { flag, rx })
    }

    /// A handle that never fires (tests, embedding).
    pub fn never() -> Self {
        let (_tx, rx) = smol::channel::bounded(1);
        // Keep the channel open forever without a sender task: leak the sender.
        std::mem::forget(_tx);
        Self {
            flag: Arc::new(AtomicBool::new(false)),
            rx,
        }
    }

    /// Asks for shutdown from inside the process.
    pub fn trigger(&self) {
        self.flag.store(true, Ordering::SeqCst);
    }

    pub fn requested(&self) -> bool {
        self.flag.load(Ordering::SeqCst)
    }

    /// Completes when shutdown is requested.
    pub async fn wait(&self) {
        while !self.requested() {
            // Wakes on a signal; the timeout also notices `trigger()`.
            let _ = smol::future::or(
                async {
                    let _ = self.rx.recv().await;
                },
                async {
                    smol::Timer::after(std::time::Duration::from_millis(100)).await;
                },
            )
            .await;
        }
    }
}
