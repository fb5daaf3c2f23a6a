// Reads every message of an MCAP episode the way the Foxglove app does: @mcap/core's
// indexed reader, each schema's FileDescriptorSet decoded with protobufjs.
// usage: node read_episode.mjs FILE.mcap   -> prints a JSON summary on stdout
import { createHash } from "node:crypto";
import { open } from "node:fs/promises";
import { McapIndexedReader } from "@mcap/core";
import { FileHandleReadable } from "@mcap/nodejs";
import protobuf from "protobufjs";
import descriptor from "protobufjs/ext/descriptor/index.js";

const path = process.argv[2];
const handle = await open(path, "r");
const reader = await McapIndexedReader.Initialize({ readable: new FileHandleReadable(handle) });

const typesBySchema = new Map();
for (const [id, schema] of reader.schemasById) {
  const set = descriptor.FileDescriptorSet.decode(schema.data);
  const root = protobuf.Root.fromDescriptor(set);
  typesBySchema.set(id, root.lookupType(schema.name));
}

const counts = {};
const imageSha256 = {};
const formats = {};
let decoded = 0;
for await (const message of reader.readMessages()) {
  const channel = reader.channelsById.get(message.channelId);
  const type = typesBySchema.get(channel.schemaId);
  const value = type.toObject(type.decode(message.data), { longs: Number });
  decoded += 1;
  counts[channel.topic] = (counts[channel.topic] ?? 0) + 1;
  if (type.fullName === ".foxglove.CompressedImage") {
    (imageSha256[channel.topic] ??= []).push(createHash("sha256").update(value.data).digest("hex"));
    formats[channel.topic] = value.format;
  }
  if (value.timestamp === undefined) {
    throw new Error(`${channel.topic}: message without timestamp`);
  }
}
await handle.close();
console.log(JSON.stringify({ decoded, counts, imageSha256, formats, library: reader.header.library }));
