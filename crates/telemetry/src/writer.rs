//! Writing: [`McapSink`] (an MCAP file of JSON channels) and [`Recorder`] (the bounded hand-off
//! from a control thread to a writer thread).
//!
//! The recorder never blocks and never allocates on the control thread: it owns a fixed pool
//! of record buffers, allocated at start. [`Recorder::slot`] takes a free buffer (none free:
//! the record is dropped and counted); the caller fills it in place (its vectors keep their
//! capacity) and [`Recorder::commit`] hands it to the writer thread, which serialises it,
//! writes it and returns the buffer to the pool. Dropped records are reported by
//! [`Recorder::finish`], never silently lost.
//!
//! The writer closes a chunk at least every [`FLUSH_EVERY`] (and when it reaches
//! [`CHUNK_BYTES`]) and flushes it to the file, so a process that is killed leaves a file that
//! [`crate::reader`] reads up to its last complete chunk.

use crate::Error;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TryRecvError, sync_channel};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// The longest a written record waits in an open chunk before it is flushed to the file.
pub const FLUSH_EVERY: Duration = Duration::from_millis(500);
/// Uncompressed size at which a chunk is closed.
pub const CHUNK_BYTES: u64 = 256 * 1024;

/// An MCAP file being written: JSON channels with their schemas, attachments, metadata.
pub struct McapSink {
    path: PathBuf,
    writer: mcap::Writer<BufWriter<File>>,
    messages: u64,
    last_flush: Instant,
}

impl McapSink {
    /// Create `path` (profile empty, zstd chunks compressed on this thread).
    pub fn create(path: &Path) -> Result<McapSink, Error> {
        let file = File::create(path).map_err(|e| Error::io(path, e))?;
        let writer = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .compression_level(3)
            .compression_threads(0)
            .chunk_size(Some(CHUNK_BYTES))
            .library(concat!("racecars-telemetry ", env!("CARGO_PKG_VERSION")))
            .create(BufWriter::new(file))
            .map_err(|e| Error::mcap(path, e))?;
        Ok(McapSink {
            path: path.to_path_buf(),
            writer,
            messages: 0,
            last_flush: Instant::now(),
        })
    }

    /// A JSON channel on `topic` with a JSON Schema named `schema_name`.
    pub fn channel(
        &mut self,
        topic: &str,
        schema_name: &str,
        schema: &serde_json::Value,
    ) -> Result<u16, Error> {
        let data = serde_json::to_vec(schema).map_err(|e| Error::json(&self.path, e))?;
        let sid = self
            .writer
            .add_schema(schema_name, "jsonschema", &data)
            .map_err(|e| Error::mcap(&self.path, e))?;
        self.writer
            .add_channel(sid, topic, "json", &BTreeMap::new())
            .map_err(|e| Error::mcap(&self.path, e))
    }

    /// One message on a channel, logged at `t_ns`.
    pub fn write(&mut self, channel: u16, t_ns: u64, data: &[u8]) -> Result<(), Error> {
        self.writer
            .write_to_known_channel(
                &mcap::records::MessageHeader {
                    channel_id: channel,
                    sequence: self.messages as u32,
                    log_time: t_ns,
                    publish_time: t_ns,
                },
                data,
            )
            .map_err(|e| Error::mcap(&self.path, e))?;
        self.messages += 1;
        Ok(())
    }

    /// `value` as JSON on a channel.
    pub fn write_json<T: serde::Serialize>(
        &mut self,
        channel: u16,
        t_ns: u64,
        value: &T,
        buf: &mut Vec<u8>,
    ) -> Result<(), Error> {
        buf.clear();
        serde_json::to_writer(&mut *buf, value).map_err(|e| Error::json(&self.path, e))?;
        self.write(channel, t_ns, buf)
    }

    /// A file attached to the recording.
    pub fn attach(&mut self, name: &str, media_type: &str, data: &[u8]) -> Result<(), Error> {
        self.writer
            .attach(&mcap::Attachment {
                log_time: 0,
                create_time: 0,
                name: name.to_string(),
                media_type: media_type.to_string(),
                data: std::borrow::Cow::Borrowed(data),
            })
            .map_err(|e| Error::mcap(&self.path, e))
    }

    /// A metadata record.
    pub fn metadata(&mut self, name: &str, entries: BTreeMap<String, String>) -> Result<(), Error> {
        self.writer
            .write_metadata(&mcap::records::Metadata {
                name: name.to_string(),
                metadata: entries,
            })
            .map_err(|e| Error::mcap(&self.path, e))
    }

    /// Close the open chunk and flush it to the file when [`FLUSH_EVERY`] has passed.
    pub fn flush_if_due(&mut self) -> Result<(), Error> {
        if self.last_flush.elapsed() >= FLUSH_EVERY {
            self.flush()?;
        }
        Ok(())
    }

    /// Close the open chunk and flush it to the file.
    pub fn flush(&mut self) -> Result<(), Error> {
        self.last_flush = Instant::now();
        self.writer.flush().map_err(|e| Error::mcap(&self.path, e))
    }

    /// Messages written.
    pub fn messages(&self) -> u64 {
        self.messages
    }

    /// Write the summary and the footer; the file's size.
    pub fn finish(mut self) -> Result<u64, Error> {
        self.writer
            .finish()
            .map_err(|e| Error::mcap(&self.path, e))?;
        drop(self.writer);
        Ok(std::fs::metadata(&self.path)
            .map_err(|e| Error::io(&self.path, e))?
            .len())
    }
}

/// The writer thread runs below the control thread but is never starved: nice
/// [`WRITER_NICE`] under the ordinary scheduler (Linux sets it per thread). Not SCHED_IDLE,
/// which runs only on a core that nothing else wants: with both cores of a lab PC busy (the
/// VPU, the VCU and a viewer on one machine, or a build beside them) it got no time at all and
/// the pool filled. At nice 5 the scheduler's weights (335 against 1024 at nice 0) give it at
/// least a quarter of a core against a CPU-bound process, far more than the well under a
/// millisecond a record needs every 10 ms step; a control thread with `--sched-fifo` is ahead
/// of it anyway. Refused (a sandbox): it runs at the process's priority.
pub const WRITER_NICE: i32 = 5;

fn lower_priority() {
    // SAFETY: a plain system call on this thread (its own thread id).
    unsafe {
        let tid = libc::syscall(libc::SYS_gettid) as libc::id_t;
        let _ = libc::setpriority(libc::PRIO_PROCESS, tid, WRITER_NICE);
    }
}

/// Turns a record into messages (runs on the writer thread).
pub trait RecordWriter<R>: Send + 'static {
    /// Write `record`.
    fn write(&mut self, record: &R, sink: &mut McapSink) -> Result<(), Error>;
}

/// What a recording wrote.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct RecordSummary {
    /// Records handed to the writer.
    pub records: u64,
    /// Records dropped because every buffer was in use (the writer fell behind).
    pub dropped: u64,
    /// Messages in the file.
    pub messages: u64,
    /// File size, bytes.
    pub bytes: u64,
}

/// Counters both threads see.
#[derive(Default)]
struct Shared {
    failed: Mutex<Option<String>>,
}

/// The control thread's end of a recording.
pub struct Recorder<R: Send + 'static> {
    free: Receiver<Box<R>>,
    full: Option<SyncSender<Box<R>>>,
    records: u64,
    dropped: u64,
    shared: Arc<Shared>,
    written: Arc<AtomicU64>,
    thread: Option<std::thread::JoinHandle<Result<(u64, u64), Error>>>,
}

impl<R: Send + 'static> Recorder<R> {
    /// Start a writer thread on `sink` with `buffers` records in the pool, each made by
    /// `make` (give its vectors their working capacity).
    pub fn start<W: RecordWriter<R>>(
        mut sink: McapSink,
        mut writer: W,
        buffers: usize,
        make: impl Fn() -> R,
    ) -> Result<Recorder<R>, Error> {
        let buffers = buffers.max(1);
        let (free_tx, free) = sync_channel::<Box<R>>(buffers);
        let (full, full_rx) = sync_channel::<Box<R>>(buffers);
        for _ in 0..buffers {
            free_tx.send(Box::new(make())).map_err(|_| Error::Stopped)?;
        }
        let shared = Arc::new(Shared::default());
        let written = Arc::new(AtomicU64::new(0));
        let (sh, wr) = (shared.clone(), written.clone());
        let thread = std::thread::Builder::new()
            .name("recorder".into())
            .spawn(move || {
                lower_priority();
                let mut fail = |e: Error| {
                    *sh.failed.lock().unwrap_or_else(|p| p.into_inner()) = Some(e.to_string());
                    e
                };
                loop {
                    let rec = match full_rx.recv_timeout(FLUSH_EVERY) {
                        Ok(r) => r,
                        Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {
                            sink.flush_if_due().map_err(&mut fail)?;
                            continue;
                        }
                        Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => break,
                    };
                    writer.write(&rec, &mut sink).map_err(&mut fail)?;
                    wr.fetch_add(1, Ordering::Relaxed);
                    // The pool is as large as the channel: this never blocks.
                    let _ = free_tx.send(rec);
                    sink.flush_if_due().map_err(&mut fail)?;
                }
                let messages = sink.messages();
                Ok((messages, sink.finish().map_err(fail)?))
            })
            .map_err(|e| Error::Thread(e.to_string()))?;
        Ok(Recorder {
            free,
            full: Some(full),
            records: 0,
            dropped: 0,
            shared,
            written,
            thread: Some(thread),
        })
    }

    /// A free buffer to fill, or none (counted as dropped) when the writer is behind or
    /// has failed. Allocates nothing.
    pub fn slot(&mut self) -> Option<Box<R>> {
        match self.free.try_recv() {
            Ok(b) => Some(b),
            Err(TryRecvError::Empty | TryRecvError::Disconnected) => {
                self.dropped += 1;
                None
            }
        }
    }

    /// A free buffer, waiting for the writer to return one when all are in use (none: the
    /// writer has stopped, counted as dropped). For lock-step runs, where nothing is lost by
    /// waiting and a record should never be.
    pub fn slot_waiting(&mut self) -> Option<Box<R>> {
        match self.free.recv() {
            Ok(b) => Some(b),
            Err(_) => {
                self.dropped += 1;
                None
            }
        }
    }

    /// Hand a filled buffer to the writer. Allocates nothing, never blocks.
    pub fn commit(&mut self, record: Box<R>) {
        match self.full.as_ref().map(|f| f.try_send(record)) {
            Some(Ok(())) => self.records += 1,
            _ => self.dropped += 1,
        }
    }

    /// Records handed over so far.
    pub fn records(&self) -> u64 {
        self.records
    }

    /// Records dropped so far.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }

    /// Records the writer has written so far.
    pub fn written(&self) -> u64 {
        self.written.load(Ordering::Relaxed)
    }

    /// The writer's error, if it has failed.
    pub fn failure(&self) -> Option<String> {
        self.shared
            .failed
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .clone()
    }

    /// Wait for the writer to write what it has, write the summary; what was written.
    pub fn finish(mut self) -> Result<RecordSummary, Error> {
        self.close()
    }

    fn close(&mut self) -> Result<RecordSummary, Error> {
        drop(self.full.take());
        let Some(t) = self.thread.take() else {
            return Err(Error::Stopped);
        };
        let (messages, bytes) = t
            .join()
            .map_err(|_| Error::Thread("the recorder's thread panicked".into()))??;
        Ok(RecordSummary {
            records: self.records,
            dropped: self.dropped,
            messages,
            bytes,
        })
    }
}

impl<R: Send + 'static> Drop for Recorder<R> {
    fn drop(&mut self) {
        if self.thread.is_some() {
            let _ = self.close();
        }
    }
}
