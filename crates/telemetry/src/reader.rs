//! Reading a recording back: every message of every channel, the attachments and the metadata,
//! in file order. A file without its summary (the process was killed) is read up to its last
//! complete record; [`Recording::truncated`] then says where and why it stopped.

use crate::Error;
use std::collections::BTreeMap;
use std::path::Path;

/// One message.
#[derive(Debug, Clone)]
pub struct Message {
    /// Channel topic.
    pub topic: String,
    /// Log time, ns.
    pub log_time: u64,
    /// The payload (JSON for this project's channels).
    pub data: Vec<u8>,
}

/// A channel.
#[derive(Debug, Clone)]
pub struct ChannelInfo {
    /// Topic.
    pub topic: String,
    /// Schema name (`foxglove.SceneUpdate`, `racecars.VcuStep`, ...).
    pub schema: String,
    /// Message encoding (`json`).
    pub encoding: String,
}

/// A file read back.
#[derive(Debug, Clone, Default)]
pub struct Recording {
    /// Channels, in the order they appear.
    pub channels: Vec<ChannelInfo>,
    /// Messages, in file order.
    pub messages: Vec<Message>,
    /// Attachments: name and bytes.
    pub attachments: Vec<(String, Vec<u8>)>,
    /// Metadata records: name and entries.
    pub metadata: Vec<(String, BTreeMap<String, String>)>,
    /// Set when the file ended before its footer: what stopped the reading (the messages
    /// before it are complete).
    pub truncated: Option<String>,
}

impl Recording {
    /// Read a file.
    pub fn read(path: &Path) -> Result<Recording, Error> {
        Recording::read_topics(path, |_| true)
    }

    /// Read a file, keeping only the messages of the topics `keep` accepts (a ten-minute
    /// run's scene channels are hundreds of MB that a replay does not need).
    pub fn read_topics(path: &Path, keep: impl Fn(&str) -> bool) -> Result<Recording, Error> {
        let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
        Recording::from_bytes_keeping(&bytes, &keep).map_err(|e| match e {
            Error::Format { message, .. } => Error::Format {
                path: path.display().to_string(),
                message,
            },
            e => e,
        })
    }

    /// Read a file's bytes.
    pub fn from_bytes(bytes: &[u8]) -> Result<Recording, Error> {
        Recording::from_bytes_keeping(bytes, &|_| true)
    }

    /// Read a file's bytes, keeping the messages of the topics `keep` accepts.
    pub fn from_bytes_keeping(
        bytes: &[u8],
        keep: &dyn Fn(&str) -> bool,
    ) -> Result<Recording, Error> {
        if bytes.len() < mcap::MAGIC.len() || bytes[..mcap::MAGIC.len()] != *mcap::MAGIC {
            return Err(Error::Format {
                path: String::new(),
                message: "not an MCAP file (no MCAP magic at its start)".into(),
            });
        }
        let mut rec = Recording::default();
        let mut schemas: BTreeMap<u16, String> = BTreeMap::new();
        let mut channels: BTreeMap<u16, usize> = BTreeMap::new();
        let reader = mcap::read::LinearReader::new_with_options(
            bytes,
            mcap::read::Options::IgnoreEndMagic.into(),
        )
        .map_err(|e| Error::Format {
            path: String::new(),
            message: e.to_string(),
        })?;
        let mut footer = false;
        for r in reader {
            let r = match r {
                Ok(r) => r,
                Err(e) => {
                    rec.truncated = Some(format!(
                        "the file ends inside a record ({e}): read up to the last complete chunk"
                    ));
                    break;
                }
            };
            match r {
                mcap::records::Record::Chunk { header, data } => {
                    let inner = match mcap::read::ChunkReader::new(header, &data) {
                        Ok(c) => c,
                        Err(e) => {
                            rec.truncated = Some(format!("a chunk cannot be read: {e}"));
                            break;
                        }
                    };
                    for r in inner {
                        match r {
                            Ok(r) => rec.take(r, &mut schemas, &mut channels, keep),
                            Err(e) => {
                                rec.truncated = Some(format!("a chunk cannot be read: {e}"));
                                break;
                            }
                        }
                    }
                    if rec.truncated.is_some() {
                        break;
                    }
                }
                mcap::records::Record::Footer(_) => footer = true,
                r => rec.take(r, &mut schemas, &mut channels, keep),
            }
        }
        if !footer && rec.truncated.is_none() {
            rec.truncated = Some("the file has no footer (the writer did not finish)".into());
        }
        Ok(rec)
    }

    fn take(
        &mut self,
        r: mcap::records::Record<'_>,
        schemas: &mut BTreeMap<u16, String>,
        channels: &mut BTreeMap<u16, usize>,
        keep: &dyn Fn(&str) -> bool,
    ) {
        use mcap::records::Record;
        match r {
            Record::Schema { header, .. } => {
                schemas.insert(header.id, header.name);
            }
            Record::Channel(c) => {
                if channels.contains_key(&c.id) {
                    return;
                }
                channels.insert(c.id, self.channels.len());
                self.channels.push(ChannelInfo {
                    topic: c.topic,
                    schema: schemas.get(&c.schema_id).cloned().unwrap_or_default(),
                    encoding: c.message_encoding,
                });
            }
            Record::Message { header, data } => {
                let topic = channels
                    .get(&header.channel_id)
                    .map(|&i| self.channels[i].topic.as_str())
                    .unwrap_or_default();
                if !keep(topic) {
                    return;
                }
                let topic = topic.to_string();
                self.messages.push(Message {
                    topic,
                    log_time: header.log_time,
                    data: data.into_owned(),
                });
            }
            Record::Attachment { header, data, .. } => {
                self.attachments.push((header.name, data.into_owned()));
            }
            Record::Metadata(m) => self.metadata.push((m.name, m.metadata)),
            _ => {}
        }
    }

    /// The messages of one topic.
    pub fn topic<'a>(&'a self, topic: &'a str) -> impl Iterator<Item = &'a Message> + 'a {
        self.messages.iter().filter(move |m| m.topic == topic)
    }

    /// The messages of one topic, parsed as `T`; an error names the topic and the message.
    pub fn parse<T: serde::de::DeserializeOwned>(&self, topic: &str) -> Result<Vec<T>, Error> {
        self.topic(topic)
            .enumerate()
            .map(|(i, m)| {
                serde_json::from_slice(&m.data).map_err(|e| Error::Format {
                    path: String::new(),
                    message: format!("{topic} message {i}: {e}"),
                })
            })
            .collect()
    }

    /// An attachment by name.
    pub fn attachment(&self, name: &str) -> Option<&[u8]> {
        self.attachments
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, d)| d.as_slice())
    }

    /// A metadata record by name.
    pub fn metadata(&self, name: &str) -> Option<&BTreeMap<String, String>> {
        self.metadata
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, m)| m)
    }
}
