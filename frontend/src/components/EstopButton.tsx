// The emergency-stop button: red, large, labelled with its key, never disabled.

// What an e-stop did is shown by the page around it (the live page, the strips), in one sentence
// (estopSentence), red when it failed.

import { ESTOP_KEY_LABEL, estop } from "../live/estop";

export function EstopButton({ sessions, large }: { sessions: number[]; large?: boolean }) {
  return (
    <div class="estop-wrap">
      <button
        type="button"
        class="estop"
        style={large ? { minWidth: "260px" } : undefined}
        aria-keyshortcuts={ESTOP_KEY_LABEL}
        aria-describedby="estop-help"
        data-testid="estop"
        onClick={() => void estop(sessions)}
      >
        Stop stimulation <kbd>{ESTOP_KEY_LABEL}</kbd>
      </button>
      <span id="estop-help" class="visually-hidden">
        Emergency stop: stops all stimulation at once. Press the {ESTOP_KEY_LABEL} key from anywhere on this page.
      </span>
    </div>
  );
}
