// Read MCAP logs the way Foxglove opens them and decode every message with Foxglove's own
// libraries, so a log that passes here opens in the viewer (docs/logging.md, "Opening logs in
// Foxglove").
//
// Usage: node check_mcap.mjs [--messages OUT.jsonl] FILE.mcap [FILE.mcap ...]
//
// Prints one JSON summary on stdout: per file the reader used, the chunk compressions, and per
// topic the message count, schema name, bytes left after the decoded message (how many messages
// have any, the most) and the decoded first message, plus every failure. --messages also writes
// every decoded message as one JSON line (file, topic, log_time, publish_time, sequence,
// message), for comparing with another reader. Exit code 1 if anything failed to open or
// decode, 2 on a usage error.
//
// The reader choice copies Foxglove's McapIterableSource: the indexed reader when the file has a
// summary with chunk indexes and channels, else the stream reader over the whole file (what a
// killed recording without a footer gets).
import { open } from "node:fs/promises";
import { createWriteStream } from "node:fs";
import { isDeepStrictEqual } from "node:util";

import { McapIndexedReader, McapStreamReader } from "@mcap/core";
import { loadDecompressHandlers } from "@mcap/support";
import { parse } from "@foxglove/rosmsg";
import { MessageReader } from "@foxglove/rosmsg2-serialization";

const textDecoder = new TextDecoder();

class FileReadable {
  #handle;
  #size;

  constructor(handle, size) {
    this.#handle = handle;
    this.#size = size;
  }

  async size() {
    return this.#size;
  }

  async read(offset, length) {
    const buffer = new Uint8Array(Number(length));
    let done = 0;
    while (done < buffer.length) {
      const { bytesRead } = await this.#handle.read(
        buffer, done, buffer.length - done, Number(offset) + done);
      if (bytesRead === 0) {
        throw new Error(`read of ${length} bytes at offset ${offset} ends at the end of the file`);
      }
      done += bytesRead;
    }
    return buffer;
  }
}

// JSON has no NaN, infinities, bigints or typed arrays: they become strings and plain arrays, so
// the other side can compare values without a custom parser.
function plain(value) {
  if (typeof value === "bigint") {
    return Number.isSafeInteger(Number(value)) ? Number(value) : value.toString();
  }
  if (typeof value === "number") {
    return Number.isFinite(value) ? value : String(value);
  }
  if (ArrayBuffer.isView(value)) {
    return Array.from(value, plain);
  }
  if (Array.isArray(value)) {
    return value.map(plain);
  }
  if (value !== null && typeof value === "object") {
    return Object.fromEntries(Object.entries(value).map(([key, item]) => [key, plain(item)]));
  }
  return value;
}

function decoderFor(channel, schema) {
  // The ros2 profile: CDR messages described by the concatenated .msg text rosbag2 stores.
  if (channel.messageEncoding !== "cdr") {
    throw new Error(`message encoding ${JSON.stringify(channel.messageEncoding)}; expected "cdr"`);
  }
  if (schema === undefined) {
    throw new Error(`schema id ${channel.schemaId} is not in the file`);
  }
  if (schema.encoding !== "ros2msg") {
    throw new Error(`schema encoding ${JSON.stringify(schema.encoding)}; expected "ros2msg"`);
  }
  const reader = new MessageReader(parse(textDecoder.decode(schema.data), { ros2: true }));
  return (data) => {
    const message = reader.readMessage(data);
    return { message, trailing: data.byteLength - reader.lastReadByteLength() };
  };
}

class FileCheck {
  constructor(path, dump) {
    this.path = path;
    this.dump = dump;
    this.summary = { file: path, reader: null, profile: null, library: null, compression: [],
                     footer: false, messages: 0, topics: {}, failures: [] };
    this.channels = new Map();
    this.schemas = new Map();
  }

  fail(text) {
    this.summary.failures.push(text);
  }

  addChannel(channel, schema) {
    const topic = (this.summary.topics[channel.topic] ??= {
      schema: schema?.name ?? null, count: 0, trailing_bytes: { messages: 0, max: 0 },
      first: null });
    let decode = null;
    try {
      decode = decoderFor(channel, schema);
    } catch (error) {
      this.fail(`${channel.topic} (channel ${channel.id}): schema does not parse: ` +
                error.message);
    }
    this.channels.set(channel.id, { channel, decode, topic });
  }

  addMessage(record) {
    const entry = this.channels.get(record.channelId);
    if (entry === undefined) {
      this.fail(`message at log time ${record.logTime} on channel ${record.channelId}, which ` +
                "no channel record declares");
      return;
    }
    this.summary.messages += 1;
    entry.topic.count += 1;
    if (entry.decode === null) {
      return;
    }
    let decoded;
    try {
      decoded = entry.decode(record.data);
    } catch (error) {
      this.fail(`${entry.channel.topic}: message ${entry.topic.count} (log time ` +
                `${record.logTime}) does not decode: ${error.message}`);
      return;
    }
    // CDR readers ignore bytes after the message; DDS pads some payloads to 4 bytes.
    if (decoded.trailing > 0) {
      const trailing = entry.topic.trailing_bytes;
      trailing.messages += 1;
      trailing.max = Math.max(trailing.max, decoded.trailing);
    }
    const message = plain(decoded.message);
    entry.topic.first ??= message;
    this.dump?.write(JSON.stringify({
      file: this.path, topic: entry.channel.topic, log_time: record.logTime.toString(),
      publish_time: record.publishTime.toString(), sequence: record.sequence, message }) + "\n");
  }

  async readIndexed(reader) {
    this.summary.reader = "indexed";
    this.summary.footer = true;
    this.summary.profile = reader.header.profile;
    this.summary.library = reader.header.library;
    this.summary.compression = [...new Set(reader.chunkIndexes.map((chunk) => chunk.compression))];
    for (const channel of reader.channelsById.values()) {
      this.addChannel(channel, reader.schemasById.get(channel.schemaId));
    }
    const counted = new Map();
    for await (const record of reader.readMessages({ validateCrcs: true })) {
      counted.set(record.channelId, (counted.get(record.channelId) ?? 0) + 1);
      this.addMessage(record);
    }
    // Foxglove shows the statistics' counts: they must be what the file holds.
    for (const [id, expected] of reader.statistics?.channelMessageCounts ?? []) {
      const found = counted.get(id) ?? 0;
      if (BigInt(found) !== expected) {
        this.fail(`channel ${id}: statistics say ${expected} messages, the chunks hold ${found}`);
      }
    }
  }

  async readStream(handle, decompressHandlers) {
    this.summary.reader = "stream";
    const reader = new McapStreamReader({ decompressHandlers, includeChunks: true });
    for await (const data of handle.createReadStream({ start: 0, autoClose: false })) {
      reader.append(data);
      for (let record; (record = reader.nextRecord()); ) {
        this.streamRecord(record);
      }
    }
    this.summary.footer = reader.done();
    // A cut file ends inside a record; Foxglove shows what came before, as here.
    this.summary.unread_bytes = reader.bytesRemaining();
    if (this.summary.profile === null) {
      this.fail("no MCAP header record: not an MCAP file");
    }
  }

  streamRecord(record) {
    switch (record.type) {
      case "Header":
        this.summary.profile = record.profile;
        this.summary.library = record.library;
        break;
      case "Chunk":
        if (!this.summary.compression.includes(record.compression)) {
          this.summary.compression.push(record.compression);
        }
        break;
      case "Schema": {
        // Foxglove's unindexed source refuses a repeated id with other contents.
        const known = this.schemas.get(record.id);
        if (known !== undefined && !isDeepStrictEqual(known, record)) {
          this.fail(`schema id ${record.id} repeated with different contents`);
        }
        this.schemas.set(record.id, record);
        break;
      }
      case "Channel": {
        const known = this.channels.get(record.id);
        if (known === undefined) {
          this.addChannel(record, this.schemas.get(record.schemaId));
        } else if (!isDeepStrictEqual(known.channel, record)) {
          this.fail(`channel id ${record.id} repeated with different contents`);
        }
        break;
      }
      case "Message":
        this.addMessage(record);
        break;
      default:
        break;
    }
  }

  async run(decompressHandlers) {
    let handle;
    try {
      handle = await open(this.path, "r");
      const size = BigInt((await handle.stat()).size);
      let indexed;
      try {
        indexed = await McapIndexedReader.Initialize({
          readable: new FileReadable(handle, size), decompressHandlers });
      } catch (error) {
        this.summary.index_error = error.message;
      }
      if (indexed !== undefined && indexed.chunkIndexes.length > 0 &&
          indexed.channelsById.size > 0) {
        await this.readIndexed(indexed);
      } else {
        await this.readStream(handle, decompressHandlers);
      }
    } catch (error) {
      this.fail(`reading stopped: ${error.message}`);
    } finally {
      await handle?.close();
    }
    return this.summary;
  }
}

async function main(argv) {
  const files = [];
  let dumpPath = null;
  for (let i = 0; i < argv.length; i += 1) {
    if (argv[i] === "--messages") {
      dumpPath = argv[(i += 1)];
    } else {
      files.push(argv[i]);
    }
  }
  if (files.length === 0 || dumpPath === undefined) {
    process.stderr.write("usage: node check_mcap.mjs [--messages OUT.jsonl] FILE.mcap ...\n");
    return 2;
  }
  const dump = dumpPath === null ? null : createWriteStream(dumpPath);
  const decompressHandlers = await loadDecompressHandlers();
  const summaries = [];
  for (const path of files) {
    summaries.push(await new FileCheck(path, dump).run(decompressHandlers));
  }
  if (dump !== null) {
    await new Promise((resolve, reject) => {
      dump.end((error) => (error ? reject(error) : resolve()));
    });
  }
  const failures = summaries.reduce((sum, summary) => sum + summary.failures.length, 0);
  process.stdout.write(JSON.stringify({ files: summaries, failures }, null, 1) + "\n");
  return failures === 0 ? 0 : 1;
}

process.exitCode = await main(process.argv.slice(2));
