// A download the page fetches itself, so that a refusal reaches the clinician as the server's
// sentence: a plain link saved the server's error answer as a file ("true.json", a recording
// whose rate EDF cannot store) and showed nothing on the page.

import type { ComponentChildren } from "preact";
import { useState } from "preact/hooks";
import { detailOf } from "../api/client";

/** The file name a Content-Disposition header gives (RFC 6266: filename* first), or null. */
export function dispositionName(header: string | null): string | null {
  if (!header) return null;
  const star = /filename\*\s*=\s*[^']*'[^']*'([^;]+)/i.exec(header);
  if (star) {
    try {
      return decodeURIComponent(star[1].trim());
    } catch {
      // a malformed encoding: the plain name, if any
    }
  }
  const plain = /filename\s*=\s*"([^"]*)"|filename\s*=\s*([^;]+)/i.exec(header);
  return plain ? (plain[1] ?? plain[2]).trim() : null;
}

/** Fetch ``url`` and save it under the server's name (else ``fallback``); resolves to the
 * server's sentence when it refuses, or null when saved. */
export async function download(url: string, fallback: string, fetcher: typeof fetch = fetch): Promise<string | null> {
  let response: Response;
  try {
    response = await fetcher(url, { credentials: "same-origin" });
  } catch {
    return detailOf(0, null);
  }
  if (!response.ok) {
    let body: unknown = null;
    try {
      body = await response.json();
    } catch {
      body = null;
    }
    return detailOf(response.status, body, response.statusText);
  }
  const blob = await response.blob();
  const link = document.createElement("a");
  link.href = URL.createObjectURL(blob);
  link.download = dispositionName(response.headers.get("content-disposition")) ?? fallback;
  document.body.appendChild(link);
  link.click();
  link.remove();
  setTimeout(() => URL.revokeObjectURL(link.href), 60_000);
  return null;
}

export function DownloadButton({ url, fallback, children, onError }: { url: string; fallback: string; children: ComponentChildren; onError: (sentence: string | null) => void }) {
  const [busy, setBusy] = useState(false);
  return (
    <a
      class="button"
      href={url}
      aria-busy={busy ? "true" : undefined}
      onClick={(e) => {
        e.preventDefault();
        if (busy) return;
        setBusy(true);
        onError(null);
        void download(url, fallback)
          .then(onError)
          .finally(() => setBusy(false));
      }}
    >
      {children}
    </a>
  );
}
