//! The worker pool that runs the dynamics engine and the optimiser: a fixed
//! number of threads fed through a bounded queue. A request that finds the
//! queue full is refused at once (503), never left waiting without bound;
//! the batch runner waits for room instead.

use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use tokio::sync::{mpsc, oneshot};

type Job = Box<dyn FnOnce() + Send>;

/// Why a job was not run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Refused {
    /// Every worker is busy and the queue is full.
    Full,
    /// The pool has shut down.
    Closed,
}

/// A fixed pool of worker threads behind a bounded queue.
pub(crate) struct Pool {
    sender: Mutex<Option<mpsc::Sender<Job>>>,
    capacity: usize,
    threads: Mutex<Vec<JoinHandle<()>>>,
}

impl Pool {
    /// Starts `workers` threads (at least one) behind a queue of `capacity` jobs (at least one).
    pub(crate) fn new(workers: usize, capacity: usize) -> Self {
        let capacity = capacity.max(1);
        let (sender, receiver) = mpsc::channel::<Job>(capacity);
        let receiver = Arc::new(Mutex::new(receiver));
        let threads = (0..workers.max(1))
            .map(|n| {
                let receiver = Arc::clone(&receiver);
                std::thread::Builder::new()
                    .name(format!("velopace-worker-{n}"))
                    .spawn(move || {
                        loop {
                            // The lock is held only while waiting for the next job.
                            let job = match receiver.lock() {
                                Ok(mut r) => r.blocking_recv(),
                                Err(_) => None,
                            };
                            match job {
                                // A panicking job drops its result sender (the
                                // caller sees an internal error); the worker lives on.
                                Some(job) => {
                                    if std::panic::catch_unwind(std::panic::AssertUnwindSafe(job)).is_err() {
                                        tracing::error!("a job panicked on a worker");
                                    }
                                }
                                None => break,
                            }
                        }
                    })
                    .expect("spawning a worker thread")
            })
            .collect();
        Self { sender: Mutex::new(Some(sender)), capacity, threads: Mutex::new(threads) }
    }

    fn sender(&self) -> Option<mpsc::Sender<Job>> {
        self.sender.lock().ok().and_then(|s| s.clone())
    }

    /// Queues `f` if there is room; its result arrives on the receiver.
    pub(crate) fn try_run<T: Send + 'static>(&self, f: impl FnOnce() -> T + Send + 'static) -> Result<oneshot::Receiver<T>, Refused> {
        let sender = self.sender().ok_or(Refused::Closed)?;
        let (tx, rx) = oneshot::channel();
        sender
            .try_send(Box::new(move || {
                let _ = tx.send(f());
            }))
            .map_err(|e| match e {
                mpsc::error::TrySendError::Full(_) => Refused::Full,
                mpsc::error::TrySendError::Closed(_) => Refused::Closed,
            })?;
        Ok(rx)
    }

    /// Queues `f`, waiting for room, and awaits its result.
    pub(crate) async fn run<T: Send + 'static>(&self, f: impl FnOnce() -> T + Send + 'static) -> Result<T, Refused> {
        let sender = self.sender().ok_or(Refused::Closed)?;
        let (tx, rx) = oneshot::channel();
        sender
            .send(Box::new(move || {
                let _ = tx.send(f());
            }))
            .await
            .map_err(|_| Refused::Closed)?;
        rx.await.map_err(|_| Refused::Closed)
    }

    /// Jobs waiting for a worker.
    pub(crate) fn queued(&self) -> usize {
        self.sender().map_or(0, |s| self.capacity - s.capacity())
    }

    pub(crate) fn capacity(&self) -> usize {
        self.capacity
    }

    /// Stops taking jobs, lets the queued ones finish and joins the threads.
    pub(crate) fn shutdown(&self) {
        if let Ok(mut s) = self.sender.lock() {
            s.take();
        }
        let threads = self.threads.lock().map(|mut t| std::mem::take(&mut *t)).unwrap_or_default();
        for t in threads {
            let _ = t.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::mpsc as std_mpsc;

    #[tokio::test]
    async fn a_full_queue_refuses_and_queued_jobs_all_run() {
        let pool = Pool::new(1, 2);
        let (gate_tx, gate_rx) = std_mpsc::channel::<()>();
        let (started_tx, started_rx) = std_mpsc::channel::<()>();
        // Occupy the worker until the gate opens.
        let first = pool
            .try_run(move || {
                started_tx.send(()).unwrap();
                gate_rx.recv().unwrap();
                1
            })
            .unwrap();
        started_rx.recv().unwrap();
        let queued: Vec<_> = (2..4).map(|n| pool.try_run(move || n).unwrap()).collect();
        assert_eq!(pool.queued(), 2);
        assert_eq!(pool.try_run(|| 0).err(), Some(Refused::Full));
        gate_tx.send(()).unwrap();
        assert_eq!(first.await.unwrap(), 1);
        let mut got = Vec::new();
        for rx in queued {
            got.push(rx.await.unwrap());
        }
        assert_eq!(got, vec![2, 3]);
        assert_eq!(pool.run(|| 7).await, Ok(7));
        // A panicking job is reported as lost, and the worker keeps working.
        let lost = pool.try_run(|| -> i32 { panic!("a bug") }).unwrap();
        assert!(lost.await.is_err());
        assert_eq!(pool.run(|| 8).await, Ok(8));
        pool.shutdown();
        assert_eq!(pool.try_run(|| 0).err(), Some(Refused::Closed));
    }
}
