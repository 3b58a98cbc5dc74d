//! Publishing and subscribing by type name, for the bag tools: the bag (or DDS discovery)
//! names a type, the msgs crate knows it, and ros2-client needs it statically typed.

use std::rc::Rc;

use anyhow::anyhow;
use metriscope_msgs::RosMessage;
use ros2_client::{MessageTypeName, Name, QosProfile};

/// A publisher that takes CDR bytes of its type.
pub trait DynPublisher {
    fn publish_cdr(&self, data: &[u8]) -> anyhow::Result<()>;
}

struct Typed<T: RosMessage + ros2_client::Message> {
    topic: String,
    publisher: ros2_client::Publisher<T>,
}

impl<T: RosMessage + ros2_client::Message> DynPublisher for Typed<T> {
    fn publish_cdr(&self, data: &[u8]) -> anyhow::Result<()> {
        let msg: T = metriscope_msgs::from_cdr(data)?;
        self.publisher
            .publish(msg)
            .map_err(|e| anyhow!("publishing on {}: {e}", self.topic))
    }
}

fn topic_of<T: RosMessage>(
    node: &ros2_client::Node,
    topic: &str,
    qos: &QosProfile,
) -> anyhow::Result<rustdds::Topic> {
    let name = Name::parse(topic).map_err(|e| anyhow!("topic {topic}: {e:?}"))?;
    node.create_topic(&name, MessageTypeName::new(T::PACKAGE, T::NAME), qos)
        .map_err(|e| anyhow!("creating topic {topic}: {e:?}"))
}

fn make_typed<T: RosMessage + ros2_client::Message>(
    node: &mut ros2_client::Node,
    topic: &str,
    qos: QosProfile,
) -> anyhow::Result<Box<dyn DynPublisher>> {
    let t = topic_of::<T>(node, topic, &qos)?;
    let publisher = node
        .create_publisher::<T>(&t, Some(qos))
        .map_err(|e| anyhow!("creating publisher on {topic}: {e:?}"))?;
    Ok(Box::new(Typed {
        topic: topic.to_owned(),
        publisher,
    }))
}

/// A publisher for `type_name` (`pkg/msg/Type`), or `None` if the type is not known.
pub fn publisher(
    node: &mut ros2_client::Node,
    topic: &str,
    type_name: &str,
    qos: QosProfile,
) -> anyhow::Result<Option<Box<dyn DynPublisher>>> {
    macro_rules! try_type {
        ($t:ty) => {
            if type_name == <$t as RosMessage>::type_name() {
                return make_typed::<$t>(node, topic, qos).map(Some);
            }
        };
    }
    metriscope_msgs::for_each_message_type!(try_type);
    Ok(None)
}

/// One received message, re-encoded as CDR (our mirrors are exact, so the bytes are what
/// a rosbag2 recorder stores), with its DDS timestamps (ns).
#[derive(Debug)]
pub struct Received {
    pub topic: Rc<str>,
    pub data: Vec<u8>,
    pub received_ns: Option<i64>,
    pub source_ns: Option<i64>,
}

fn spawn_typed<T: RosMessage + ros2_client::Message>(
    node: &mut ros2_client::Node,
    topic: &str,
    qos: QosProfile,
    executor: &smol::LocalExecutor<'static>,
    tx: smol::channel::Sender<Received>,
) -> anyhow::Result<()> {
    let t = topic_of::<T>(node, topic, &qos)?;
    let sub = node
        .create_subscription::<T>(&t, Some(qos))
        .map_err(|e| anyhow!("creating subscription on {topic}: {e:?}"))?;
    let name: Rc<str> = topic.into();
    executor
        .spawn(async move {
            use futures::StreamExt;
            let stream = sub.async_stream();
            futures::pin_mut!(stream);
            while let Some(item) = stream.next().await {
                match item {
                    Ok((msg, info)) => match metriscope_msgs::to_cdr(&msg) {
                        Ok(data) => {
                            let r = Received {
                                topic: name.clone(),
                                data,
                                received_ns: info.received_timestamp().map(|t| t.to_nanos()),
                                source_ns: info.source_timestamp().map(|t| t.to_nanos()),
                            };
                            if tx.send(r).await.is_err() {
                                break;
                            }
                        }
                        Err(e) => log::error!("{name}: {e}"),
                    },
                    Err(e) => log::error!("{name}: cannot read message: {e}"),
                }
            }
        })
        .detach();
    Ok(())
}

/// Subscribes to `topic` of `type_name` and forwards every message to `tx`. `Ok(false)` if
/// the type is not known.
pub fn subscribe(
    node: &mut ros2_client::Node,
    topic: &str,
    type_name: &str,
    qos: QosProfile,
    executor: &smol::LocalExecutor<'static>,
    tx: smol::channel::Sender<Received>,
) -> anyhow::Result<bool> {
    macro_rules! try_type {
        ($t:ty) => {
            if type_name == <$t as RosMessage>::type_name() {
                spawn_typed::<$t>(node, topic, qos, executor, tx)?;
                return Ok(true);
            }
        };
    }
    metriscope_msgs::for_each_message_type!(try_type);
    Ok(false)
}

/// `sensor_msgs::msg::dds_::Image_` → `sensor_msgs/msg/Image`.
pub fn ros_type_from_dds(dds: &str) -> Option<String> {
    let mut parts = dds.split("::");
    let pkg = parts.next()?;
    let kind = parts.next()?;
    let dds_ = parts.next()?;
    let ty = parts.next()?.strip_suffix('_')?;
    (dds_ == "dds_" && parts.next().is_none() && !pkg.is_empty() && !ty.is_empty())
        .then(|| format!("{pkg}/{kind}/{ty}"))
}

/// `rt/camera/image_raw` → `/camera/image_raw` (ROS topics only).
pub fn ros_topic_from_dds(dds: &str) -> Option<String> {
    dds.strip_prefix("rt/").map(|t| format!("/{t}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dds_names() {
        assert_eq!(
            ros_type_from_dds("sensor_msgs::msg::dds_::Image_").as_deref(),
            Some("sensor_msgs/msg/Image")
        );
        assert_eq!(ros_type_from_dds("Foo"), None);
        assert_eq!(
            ros_topic_from_dds("rt/camera/image_raw").as_deref(),
            Some("/camera/image_raw")
        );
        assert_eq!(ros_topic_from_dds("rq/x/srvRequest"), None);
    }
}
